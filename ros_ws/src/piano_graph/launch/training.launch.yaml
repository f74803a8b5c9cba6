# Distributed acting over DDS: GRAPHS live graphs (each a sim, a score and a policy node in the
# namespace /gK) feed one learner, whose checkpoints the policy nodes follow:
#   ros2 launch piano_graph training.launch.yaml graphs:=3 piece:=twinkle
# With learner:=false it starts the graphs alone (for a learner_node started elsewhere in the
# ROS domain, whose `graphs` names them). With samples_per_insert:=K the learner holds
# the graphs (on /piano/learner/hold) whenever it falls behind K updates per stored transition.
# Ctrl-C stops every node; the learner logs each graph's counters at exit.
launch:
- arg:
    name: graphs
    default: "1"
    description: live graphs, 1 to 8 (namespaces /g0 ... /g7)
- arg:
    name: piece
    default: twinkle
    description: the piece every graph plays, a repertoire name or a MIDI path
- arg:
    name: encoder
    default: rnn
    description: the learner's observation encoder (mlp, rnn, gru, lstm, attention)
- arg:
    name: samples_per_insert
    default: "0.0"
    description: "updates per stored transition the graphs are held to (0: off)"
- arg:
    name: out
    default: runs/learner
    description: the learner's run directory (checkpoints, metrics)
- arg:
    name: seed
    default: "0"
    description: seeds the learner; graph K's sim and policy node take seed + K
- arg:
    name: learner
    default: "true"
    description: start the learner here (false on a machine that only adds graphs)

- node:
    if: $(var learner)
    pkg: piano_policy
    exec: learner_node
    name: learner_node
    output: screen
    param:
    - {name: graphs, value: "$(eval \"'[' + ','.join('/g%d' % k for k in range($(var graphs))) + ']'\")"}
    - {name: encoder, value: $(var encoder)}
    - {name: samples_per_insert, value: $(var samples_per_insert)}
    - {name: out, value: $(var out)}
    - {name: seed, value: $(var seed)}

- group:
    if: $(eval "$(var graphs) > 0")
    children:
    - push_ros_namespace:
        namespace: /g0
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: follow, value: /piano/checkpoint}
        - {name: hold_topic, value: /piano/learner/hold}
        - {name: encoder, value: $(var encoder)}
        - {name: deterministic, value: false}
        - {name: seed, value: $(eval "$(var seed) + 0")}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(eval "$(var seed) + 0")}
        # the score, the player and the learner listen before the first step
        - {name: wait_for_subscribers, value: 3}

- group:
    if: $(eval "$(var graphs) > 1")
    children:
    - push_ros_namespace:
        namespace: /g1
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: follow, value: /piano/checkpoint}
        - {name: hold_topic, value: /piano/learner/hold}
        - {name: encoder, value: $(var encoder)}
        - {name: deterministic, value: false}
        - {name: seed, value: $(eval "$(var seed) + 1")}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(eval "$(var seed) + 1")}
        # the score, the player and the learner listen before the first step
        - {name: wait_for_subscribers, value: 3}

- group:
    if: $(eval "$(var graphs) > 2")
    children:
    - push_ros_namespace:
        namespace: /g2
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: follow, value: /piano/checkpoint}
        - {name: hold_topic, value: /piano/learner/hold}
        - {name: encoder, value: $(var encoder)}
        - {name: deterministic, value: false}
        - {name: seed, value: $(eval "$(var seed) + 2")}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(eval "$(var seed) + 2")}
        # the score, the player and the learner listen before the first step
        - {name: wait_for_subscribers, value: 3}

- group:
    if: $(eval "$(var graphs) > 3")
    children:
    - push_ros_namespace:
        namespace: /g3
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: follow, value: /piano/checkpoint}
        - {name: hold_topic, value: /piano/learner/hold}
        - {name: encoder, value: $(var encoder)}
        - {name: deterministic, value: false}
        - {name: seed, value: $(eval "$(var seed) + 3")}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(eval "$(var seed) + 3")}
        # the score, the player and the learner listen before the first step
        - {name: wait_for_subscribers, value: 3}

- group:
    if: $(eval "$(var graphs) > 4")
    children:
    - push_ros_namespace:
        namespace: /g4
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: follow, value: /piano/checkpoint}
        - {name: hold_topic, value: /piano/learner/hold}
        - {name: encoder, value: $(var encoder)}
        - {name: deterministic, value: false}
        - {name: seed, value: $(eval "$(var seed) + 4")}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(eval "$(var seed) + 4")}
        # the score, the player and the learner listen before the first step
        - {name: wait_for_subscribers, value: 3}

- group:
    if: $(eval "$(var graphs) > 5")
    children:
    - push_ros_namespace:
        namespace: /g5
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: follow, value: /piano/checkpoint}
        - {name: hold_topic, value: /piano/learner/hold}
        - {name: encoder, value: $(var encoder)}
        - {name: deterministic, value: false}
        - {name: seed, value: $(eval "$(var seed) + 5")}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(eval "$(var seed) + 5")}
        # the score, the player and the learner listen before the first step
        - {name: wait_for_subscribers, value: 3}

- group:
    if: $(eval "$(var graphs) > 6")
    children:
    - push_ros_namespace:
        namespace: /g6
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: follow, value: /piano/checkpoint}
        - {name: hold_topic, value: /piano/learner/hold}
        - {name: encoder, value: $(var encoder)}
        - {name: deterministic, value: false}
        - {name: seed, value: $(eval "$(var seed) + 6")}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(eval "$(var seed) + 6")}
        # the score, the player and the learner listen before the first step
        - {name: wait_for_subscribers, value: 3}

- group:
    if: $(eval "$(var graphs) > 7")
    children:
    - push_ros_namespace:
        namespace: /g7
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: follow, value: /piano/checkpoint}
        - {name: hold_topic, value: /piano/learner/hold}
        - {name: encoder, value: $(var encoder)}
        - {name: deterministic, value: false}
        - {name: seed, value: $(eval "$(var seed) + 7")}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(eval "$(var seed) + 7")}
        # the score, the player and the learner listen before the first step
        - {name: wait_for_subscribers, value: 3}

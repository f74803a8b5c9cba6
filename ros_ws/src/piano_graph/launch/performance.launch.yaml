# One performance of a piece through the whole graph, recorded and scored:
#   ros2 launch piano_graph performance.launch.yaml piece:=twinkle player:=expert
# The sim starts the episode once the score, the player, the evaluator and the recorder listen
# (wait_for_subscribers), plays it once and idles; the evaluator writes the report at its end.
# Ctrl-C stops the graph and closes the bag. ./scripts/play starts its graph from this file.
launch:
- arg:
    name: piece
    default: fur_elise
    description: the piece, a repertoire name or a MIDI path
- arg:
    name: player
    default: expert
    description: "who plays: expert (the IK expert) or network (a policy network)"
- arg:
    name: checkpoint
    default: ""
    description: "player:=network: the policy checkpoint (.pt) to play; empty: a fresh network"
- arg:
    name: seed
    default: "0"
    description: seeds the sim's episode and a fresh network
- arg:
    name: search
    default: "false"
    description: "player:=expert: search the forearm commands through a copy of the simulation
      (better, about 50 times slower)"
- arg:
    name: bag
    default: performance_bag
    description: the bag directory the recorder writes (it must not exist yet)
- arg:
    name: report
    default: ""
    description: "the report the evaluator writes at the end of the episode (empty: none; the
      evaluator logs its summary either way)"
- arg:
    name: namespace
    default: /
    description: the namespace of the whole graph (its topics are under NAMESPACE/piano)

- group:
    children:
    - push_ros_namespace:
        namespace: $(var namespace)
    - let:
        name: topic_namespace
        value: $(eval "'$(var namespace)'.rstrip('/') + '/piano'")
    - node:
        pkg: piano_eval
        exec: record
        # no name: a __node remapping would rename its hidden parameter reader node too
        output: screen
        args: >-
          -o $(var bag) --namespace $(var topic_namespace)
          --metadata piece=$(var piece) --metadata seed=$(var seed)
          --metadata player=$(var player) --metadata checkpoint=$(var checkpoint)
    - node:
        pkg: piano_eval
        exec: evaluator_node
        name: evaluator_node
        output: screen
        param:
        - {name: report_path, value: $(var report)}
    - node:
        pkg: piano_score
        exec: score_node
        name: score_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
    - node:
        if: $(eval "'$(var player)' == 'expert'")
        pkg: piano_expert
        exec: expert_node
        name: expert_node
        output: screen
        param:
        - {name: piece, value: $(var piece)}
        - {name: forearm_search, value: $(var search)}
    - node:
        if: $(eval "'$(var player)' == 'network'")
        pkg: piano_policy
        exec: policy_node
        name: policy_node
        output: screen
        param:
        - {name: checkpoint, value: $(var checkpoint)}
        - {name: seed, value: $(var seed)}
        # the piece a residual checkpoint's expert plans (the score node's)
        - {name: score.piece, value: $(var piece)}
    - node:
        pkg: piano_sim
        exec: sim_node
        name: sim_node
        output: screen
        param:
        - {name: seed, value: $(var seed)}
        - {name: max_episodes, value: 1}
        - {name: wait_for_subscribers, value: 4}

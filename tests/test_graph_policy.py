"""policy_node in the graph: the env's observation, lockstep play, checkpoint swaps."""

import numpy as np
import pytest

from piano_graph.goal_message import goal_window_message
from piano_score.config import ScoreConfig, load_trajectory

PIECE = "twinkle"


@pytest.fixture(scope="module")
def env():
    from piano_sim.env import make_env

    return make_env(PIECE, seed=0)


def fresh_policy(env, seed, encoder="rnn", lookahead=None):
    from piano_policy.layout import ObservationLayout
    from piano_policy.networks import NetworkConfig
    from piano_policy.policy import Policy
    from piano_sim.observation import observation_space

    space = env.observation_space
    if lookahead is not None:
        space = observation_space(lookahead, env.physics.joints_per_hand)
    return Policy.fresh(ObservationLayout.from_space(space), NetworkConfig(encoder=encoder), seed)


def state_messages(env, episode, step, stamp_ns):
    """The sim's JointState and KeyboardState of the env's current state."""
    from sensor_msgs.msg import JointState

    from piano_interfaces.msg import KeyboardState

    physics = env.physics
    joints = JointState(name=list(physics.joint_names), position=physics.joint_positions.tolist())
    keyboard = KeyboardState(episode=episode, step=step)
    keyboard.key_state = physics.key_state.astype(np.float32).tolist()
    keyboard.key_activation = physics.key_activation.tolist()
    keyboard.sustain_state = float(physics.sustain_state)
    for msg in (joints, keyboard):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return joints, keyboard


def test_node_observation_equals_env_observation(env):
    from piano_graph.goal_message import goal_window_arrays
    from piano_policy.graph_state import ObservationJoiner

    trajectory = load_trajectory(ScoreConfig(piece=PIECE))
    joiner = ObservationJoiner(env.physics.joint_names)
    observation, _ = env.reset(seed=0)
    rng = np.random.default_rng(1)
    for step in range(30):
        joints, keyboard = state_messages(env, 0, step, step * 50_000_000)
        goal = goal_window_message(trajectory, 0, step, 10)
        # parts arrive in any order
        parts = [
            lambda: joiner.add_goal(goal, goal_window_arrays(goal)),
            lambda: joiner.add_keyboard(keyboard),
            lambda: joiner.add_joint_state(joints),
        ]
        for i in rng.permutation(3):
            assert joiner.ready() == []
            parts[i]()
        [(episode, ready_step, built, _)] = joiner.ready()
        assert (episode, ready_step) == (0, step)
        assert built.keys() == observation.keys()
        for key in observation:
            assert np.array_equal(built[key], observation[key]), (step, key)
        observation, *_ = env.step(rng.uniform(-1, 1, 45).astype(np.float32))


def test_policy_node_drives_the_sim_in_lockstep_like_the_env(graph, ros_node, env):
    from piano_graph.ros_graph import EPISODE_QOS, STEP_HISTORY_QOS
    from piano_interfaces.msg import EpisodeEvent, HandCommand
    from piano_sim.actions import canonical_to_actuator

    steps = 50
    piece = load_trajectory(ScoreConfig(piece=PIECE))
    path = graph.tmp_path / "short.mid"
    short = _truncated_piece(path, steps)
    commands, events = [], []
    # with the publisher's history: the graph may play its first steps before this matches
    ros_node.create_subscription(HandCommand, "/piano/command", commands.append, STEP_HISTORY_QOS)
    ros_node.create_subscription(EpisodeEvent, "/piano/episode", events.append, EPISODE_QOS)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={path}")
    graph.ros2("run", "piano_policy", "policy_node", "--ros-args", "-p", "seed:=3")
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")
    ended = ros_node.spin_until(
        lambda: any(e.event == EpisodeEvent.END for e in events), timeout=120
    )
    assert ended, sim.output
    assert ros_node.spin_until(lambda: any(c.step == short - 1 for c in commands), timeout=30)
    # an answer is sent again when the sim publishes a state again (before all nodes were up)
    steps = [c.step for c in commands]
    assert steps == [0] * steps.count(0) + list(range(1, short))
    assert all(list(c.position) == list(commands[0].position) for c in commands if c.step == 0)
    commands = commands[steps.count(0) - 1 :]
    assert piece.keys[:short].any()

    from piano_sim.env import make_env

    env = make_env(load_trajectory(ScoreConfig(piece=str(path))), seed=0)
    policy = fresh_policy(env, seed=3)
    observation, _ = env.reset(seed=0)
    for command in commands:
        action = policy.act(env.flatten(observation))
        expected = canonical_to_actuator(np.asarray(action, np.float64), env.physics.ctrl_range)
        # one conversion (piano_sim.actions) in the env and the node: equal to the last bit
        assert list(command.position) == expected.tolist(), command.step
        observation, *_ = env.step(action)


def _truncated_piece(path, steps):
    """Twinkle's first notes as a MIDI file of `steps` frames; returns its length in frames."""
    from piano_score.music import export, load_score

    score = load_score(PIECE)
    seconds = (steps - 1) * 0.05
    notes = [n for n in score.notes if n.offset <= seconds]
    short = type(score)(notes=notes, sustain=[], name="twinkle_short")
    export(short, path)
    return len(load_score(str(path)).trajectory())


def test_checkpoint_swap_between_steps_and_refusals(graph, ros_node, env, tmp_path):
    from sensor_msgs.msg import JointState

    from piano_expert.expert import Expert
    from piano_graph.ros_graph import STEP_QOS
    from piano_interfaces.msg import GoalWindow, HandCommand, KeyboardState
    from piano_policy.residual import Residual, zero_correction
    from piano_sim.actions import canonical_to_actuator

    first, second = fresh_policy(env, seed=1), fresh_policy(env, seed=2)
    first.save(tmp_path / "first.pt")
    second.save(tmp_path / "second.pt")
    residual = fresh_policy(env, seed=5)
    zero_correction(residual.actor)
    residual.residual = Residual(0.1)
    residual.save(tmp_path / "residual.pt")
    fresh_policy(env, seed=1, lookahead=5).save(tmp_path / "lookahead5.pt")
    fresh_policy(env, seed=1, encoder="gru").save(tmp_path / "gru.pt")
    (tmp_path / "corrupt.pt").write_bytes((tmp_path / "first.pt").read_bytes()[:300])

    node = graph.ros2("run", "piano_policy", "policy_node", "--ros-args", "-p",
                      f"checkpoint:={tmp_path / 'first.pt'}")  # fmt: skip
    node.wait_for("playing .*first.pt", timeout=60)
    commands = []
    ros_node.create_subscription(HandCommand, "/piano/command", commands.append, STEP_QOS)
    publishers = {
        t: ros_node.create_publisher(t, topic, STEP_QOS)
        for t, topic in [(JointState, "/piano/joint_states"), (KeyboardState, "/piano/keyboard"),
                         (GoalWindow, "/piano/goal")]
    }  # fmt: skip
    assert ros_node.spin_until(
        lambda: all(p.get_subscription_count() for p in publishers.values()), timeout=30
    )
    trajectory = load_trajectory(ScoreConfig(piece=PIECE))
    expert, ctrl = Expert(trajectory, env.physics), env.physics.ctrl_range  # the node's score.*
    observation, _ = env.reset(seed=0)

    def play(step, policy):
        joints, keyboard = state_messages(env, 0, step, step * 50_000_000)
        for msg in (joints, goal_window_message(trajectory, 0, step, 10), keyboard):
            publishers[type(msg)].publish(msg)
        assert ros_node.spin_until(lambda: commands and commands[-1].step == step), node.output
        action = policy.act(env.flatten(env.task.observation(env.task.goal())))
        if policy.residual is None:
            expected = canonical_to_actuator(np.asarray(action, np.float64), ctrl)
        else:  # the expert's own command: the residual has learned no correction
            expected = np.clip(expert.act(step, env.physics.joint_positions), *ctrl.T)
        assert list(commands[-1].position) == expected.tolist()
        env.step_command(expected)

    play(0, first)
    swapped = graph.run("ros2", "param", "set", "/policy_node", "checkpoint",
                        str(tmp_path / "second.pt"))  # fmt: skip
    assert "Set parameter successful" in swapped.stdout, swapped
    play(1, second)
    for bad, reason in [("lookahead5.pt", "observations of 685 values"), ("gru.pt", "gru"),
                        ("corrupt.pt", "corrupt"), ("missing.pt", "missing.pt")]:  # fmt: skip
        refused = graph.run("ros2", "param", "set", "/policy_node", "checkpoint",
                            str(tmp_path / bad))  # fmt: skip
        assert refused.returncode == 1 and "Setting parameter failed" in refused.stdout, bad
        assert reason in refused.stdout.lower(), refused.stdout
    play(2, second)  # the current network keeps playing
    for policy, path in ((residual, "residual.pt"), (second, "second.pt")):
        swapped = graph.run("ros2", "param", "set", "/policy_node", "checkpoint",
                            str(tmp_path / path))  # fmt: skip
        assert "Set parameter successful" in swapped.stdout, swapped
        play(3 if policy is residual else 4, policy)  # into a residual and back
    assert node.popen.poll() is None


def start_graph(graph, piece, *sim_args, policy_args=()):
    """Score, policy and sim nodes playing `piece`: the policy node (seed 3)."""
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={piece}")
    policy = graph.ros2("run", "piano_policy", "policy_node", "--ros-args", "-p", "seed:=3",
                        *policy_args)  # fmt: skip
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", *sim_args)
    return policy, sim


def listen(ros_node, kind, topic):
    """The messages of `topic` as they come (with its publishers' history where they keep one)."""
    from piano_graph.ros_graph import EPISODE_QOS, STEP_HISTORY_QOS

    received = []
    qos = EPISODE_QOS if topic.endswith("episode") else STEP_HISTORY_QOS
    ros_node.create_subscription(kind, topic, received.append, qos)
    return received


def test_the_second_episode_plays_to_its_end(graph, ros_node):
    from piano_interfaces.msg import EpisodeEvent, HandCommand

    short = _truncated_piece(graph.tmp_path / "short.mid", 20)
    commands = listen(ros_node, HandCommand, "/piano/command")
    events = listen(ros_node, EpisodeEvent, "/piano/episode")
    _, sim = start_graph(graph, graph.tmp_path / "short.mid")  # the sim's default: run on
    assert ros_node.spin_until(
        lambda: 1 in [e.episode for e in events if e.event == EpisodeEvent.END], timeout=120
    ), sim.output
    assert ros_node.spin_until(lambda: (1, short - 1) in [(c.episode, c.step) for c in commands])
    assert "rejected" not in sim.output.replace("0 commands rejected", "")
    by_episode = {}
    for command in commands:
        by_episode.setdefault(command.episode, {})[command.step] = list(command.position)
    assert sorted(by_episode[1]) == list(range(short))
    # the same start, the same deterministic network: the second episode is the first again,
    # so its step 0 saw the joints of the reset, not those of the first episode's end
    assert by_episode[1] == by_episode[0]


def test_a_start_up_checkpoint_that_does_not_fit_is_refused_and_a_fresh_network_plays(
    graph, ros_node, env
):
    from piano_interfaces.msg import EpisodeEvent, HandCommand
    from piano_policy.layout import ObservationLayout
    from piano_policy.networks import NetworkConfig
    from piano_policy.policy import Policy
    from piano_sim.hands import joint_names
    from piano_sim.observation import observation_space

    # of the reduced action space, as the graph, but of lookahead 5 where the score's is 10
    reduced = ObservationLayout.from_space(observation_space(5, len(joint_names(True)) // 2))
    Policy.fresh(reduced, NetworkConfig(), seed=1, action_dim=39).save(graph.tmp_path / "l5.pt")
    short = _truncated_piece(graph.tmp_path / "short.mid", 20)
    commands = listen(ros_node, HandCommand, "/piano/command")
    events = listen(ros_node, EpisodeEvent, "/piano/episode")
    reduced_args = ("-p", "reduced_action_space:=true")
    policy, sim = start_graph(
        graph, graph.tmp_path / "short.mid", *reduced_args, "-p", "max_episodes:=1",
        policy_args=(*reduced_args, "-p", f"checkpoint:={graph.tmp_path / 'l5.pt'}"),
    )  # fmt: skip
    policy.wait_for(r"checkpoint refused: .*l5.pt is for observations of 679 values .* but the "
                    r"graph's have 1124 values .* \(lookahead 10, reduced_action_space True",
                    timeout=60)  # fmt: skip
    policy.wait_for("instead: playing a freshly initialised rnn network", timeout=10)
    assert ros_node.spin_until(
        lambda: any(e.event == EpisodeEvent.END for e in events), timeout=120
    ), sim.output
    assert ros_node.spin_until(lambda: any(c.step == short - 1 for c in commands))
    # the fresh network acts on the reduced action space: every command taken, none rejected
    sim.wait_for("episode 0 ended after .* steps; 0 commands rejected", timeout=10)
    assert {c.step for c in commands} == set(range(short))
    assert {len(c.position) for c in commands} == {39}
    assert policy.popen.poll() is None and "Traceback" not in policy.output


def test_the_node_holds_its_commands_while_told_and_the_sim_waits(graph, ros_node):
    from std_msgs.msg import Bool

    from piano_graph.ros_graph import EPISODE_QOS
    from piano_interfaces.msg import EpisodeEvent, HandCommand, RewardTerms

    short = _truncated_piece(graph.tmp_path / "short.mid", 20)
    commands = listen(ros_node, HandCommand, "/piano/command")
    rewards = listen(ros_node, RewardTerms, "/piano/reward")
    events = listen(ros_node, EpisodeEvent, "/piano/episode")
    policy, sim = start_graph(graph, graph.tmp_path / "short.mid", "-p", "max_episodes:=1",
                              policy_args=("-p", "hold_topic:=/learner/hold"))  # fmt: skip
    assert ros_node.spin_until(lambda: events, timeout=60), sim.output  # the episode started
    # no word on the hold topic yet: held, the state of step 0 published again and again
    # (republish_period 1 s) and unanswered
    ros_node.spin_until(lambda: False, timeout=3.0)
    assert commands == [] and rewards == [], policy.output
    assert "holding the commands until /learner/hold says" in policy.output
    hold = ros_node.create_publisher(Bool, "/learner/hold", EPISODE_QOS)
    hold.publish(Bool(data=True))  # latched: the node learns it whenever discovery matches it
    assert ros_node.spin_until(lambda: hold.get_subscription_count() > 0, timeout=60)
    ros_node.spin_until(lambda: False, timeout=2.0)
    assert commands == [] and rewards == [], policy.output
    hold.publish(Bool(data=False))
    assert ros_node.spin_until(
        lambda: any(e.event == EpisodeEvent.END for e in events), timeout=60
    ), sim.output
    assert ros_node.spin_until(lambda: any(c.step == short - 1 for c in commands))
    assert [c.step for c in commands] == list(range(short))  # the held one once, then the rest
    sim.wait_for("episode 0 ended after .* steps; 0 commands rejected", timeout=10)

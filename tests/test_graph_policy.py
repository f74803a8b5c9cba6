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
        [(episode, ready_step, built)] = joiner.ready()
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

    from piano_graph.ros_graph import STEP_QOS
    from piano_interfaces.msg import GoalWindow, HandCommand, KeyboardState
    from piano_sim.actions import canonical_to_actuator

    first, second = fresh_policy(env, seed=1), fresh_policy(env, seed=2)
    first.save(tmp_path / "first.pt")
    second.save(tmp_path / "second.pt")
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
    observation, _ = env.reset(seed=0)

    def play(step, policy):
        joints, keyboard = state_messages(env, 0, step, step * 50_000_000)
        for msg in (joints, goal_window_message(trajectory, 0, step, 10), keyboard):
            publishers[type(msg)].publish(msg)
        assert ros_node.spin_until(lambda: commands and commands[-1].step == step), node.output
        action = policy.act(env.flatten(env.task.observation(env.task.goal())))
        expected = canonical_to_actuator(np.asarray(action, np.float64), env.physics.ctrl_range)
        assert list(commands[-1].position) == expected.tolist()
        env.step(action)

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
    assert node.popen.poll() is None

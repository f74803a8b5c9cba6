"""sim_node and score_node in real processes, driven over DDS by this test."""

import numpy as np
import pytest

from piano_graph.goal_message import goal_window_arrays, goal_window_message
from piano_score.config import ScoreConfig, load_trajectory

STEPS = 100


def subscribe(node, msg_type, topic, qos=None):
    from piano_graph.ros_graph import STEP_QOS

    received = []
    node.create_subscription(msg_type, topic, received.append, qos or STEP_QOS)
    return received


def test_sim_node_lockstep_serves_every_step_once_and_rejects_bad_commands(graph, ros_node):
    from piano_graph.ros_graph import STEP_QOS
    from piano_interfaces.msg import GoalWindow, HandCommand, KeyboardState, RewardTerms
    from piano_sim.goal import Goal, goal_window
    from piano_sim.physics import PianoPhysics
    from piano_sim.task import PianoTask

    # A republish period longer than the test: any repeated step would be a bug.
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "republish_period:=60.0")
    trajectory = load_trajectory(ScoreConfig(piece="twinkle"))
    keyboards = subscribe(ros_node, KeyboardState, "/piano/keyboard")
    rewards = subscribe(ros_node, RewardTerms, "/piano/reward")
    goal_pub = ros_node.create_publisher(GoalWindow, "/piano/goal", STEP_QOS)
    command_pub = ros_node.create_publisher(HandCommand, "/piano/command", STEP_QOS)
    sim.wait_for("waiting for goals", timeout=60)
    # the first state went out before this test's subscription matched: it is republished
    graph.run("ros2", "param", "set", "/sim_node", "republish_period", "0.5")
    assert ros_node.spin_until(lambda: keyboards, timeout=30), sim.output
    graph.run("ros2", "param", "set", "/sim_node", "republish_period", "60.0")

    rng = np.random.default_rng(0)
    ctrl_range = PianoPhysics().ctrl_range
    commands = rng.uniform(ctrl_range[:, 0], ctrl_range[:, 1], size=(STEPS, len(ctrl_range)))
    commands[40, 3] = ctrl_range[3, 1] + 1.0  # out of range: clipped and counted
    bad = {
        10: [0.0] * 44,  # wrong length
        20: [float("nan")] + [0.0] * 44,  # NaN
        30: "stale",  # a command for another step
        35: "again",  # the previous step's command once more: a repeated answer, ignored
    }
    for step in range(STEPS):
        assert ros_node.spin_until(lambda: keyboards[-1].step == step, timeout=20), sim.output
        goal_pub.publish(goal_window_message(trajectory, 0, step, 10))
        if step in bad:
            previous = bad[step] in ("stale", "again")
            position = (
                commands[step if bad[step] == "stale" else step - 1].tolist()
                if previous
                else bad[step]
            )
            command_pub.publish(
                HandCommand(episode=0, step=step - 1 if previous else step, position=position)
            )
            # the sim must not step on a bad command
            assert not ros_node.spin_until(lambda: len(rewards) > step, timeout=0.3)
        command_pub.publish(HandCommand(episode=0, step=step, position=commands[step].tolist()))
    assert ros_node.spin_until(lambda: len(rewards) == STEPS and keyboards[-1].step == STEPS)

    steps = [k.step for k in keyboards]
    repeats = steps.count(0)  # state 0, published again until this test listened and answered
    assert steps == [0] * repeats + list(range(1, STEPS + 1))
    assert {k.episode for k in keyboards} == {0}
    assert [r.step for r in rewards] == list(range(STEPS))
    log = sim.output
    assert log.count("command rejected") == 3, log
    assert "has 44 values, expected 45" in log and "NaN/inf at indices [0]" in log
    assert "stale command for episode 0 step 29" in log
    assert "1 command values clipped" in log
    assert sim.popen.poll() is None

    # The node's physics is the in-process task's: the same goals and commands, the same rewards.
    task = PianoTask(PianoPhysics())
    task.reset(np.random.default_rng([0, 0]))
    for step in range(STEPS):
        arrays = goal_window_arrays(goal_window_message(trajectory, 0, step, 10))
        window = goal_window(arrays["keys"], arrays["sustain"])
        result = task.step(
            commands[step], Goal(window, arrays["fingering"], arrays["key_fingers"])
        )
        assert rewards[step].total == pytest.approx(result.reward, abs=1e-9), step
        assert rewards[step].key_press == pytest.approx(result.reward_terms["key_press"])
    final = np.asarray(keyboards[-1].key_state)
    assert np.allclose(final, task.physics.key_state, atol=1e-6)


def test_score_node_windows_match_the_core_trajectory(graph, ros_node):
    from piano_graph.ros_graph import STEP_QOS
    from piano_interfaces.msg import GoalWindow, KeyboardState

    config = ScoreConfig(piece="c_major_scale_two_hands", lookahead=3, transpose=2, stretch=1.25)
    score = graph.ros2(
        "run", "piano_score", "score_node", "--ros-args",
        "-p", f"piece:={config.piece}", "-p", "lookahead:=3",
        "-p", "transpose:=2", "-p", "stretch:=1.25",
    )  # fmt: skip
    score.wait_for("piece 'c_major_scale_two_hands'")
    trajectory = load_trajectory(config)
    goals = subscribe(ros_node, GoalWindow, "/piano/goal")
    keyboard_pub = ros_node.create_publisher(KeyboardState, "/piano/keyboard", STEP_QOS)
    assert ros_node.spin_until(lambda: keyboard_pub.get_subscription_count() > 0)
    for step in range(len(trajectory) + 2):  # past the end: the last frame's window, as the env
        keyboard_pub.publish(KeyboardState(episode=4, step=step))
        assert ros_node.spin_until(lambda: len(goals) > step, timeout=10), step
        msg = goals[step]
        assert (msg.episode, msg.step, msg.lookahead) == (4, step, 3)
        assert msg.num_steps == len(trajectory)
        frame = min(step, len(trajectory) - 1)
        keys, sustain = trajectory.window(frame, 3)
        arrays = goal_window_arrays(msg)
        assert np.array_equal(arrays["keys"], keys) and np.array_equal(arrays["sustain"], sustain)
        assert np.array_equal(arrays["fingering"], trajectory.fingering[frame])
        assert np.array_equal(arrays["key_fingers"], trajectory.key_fingers[frame])


@pytest.mark.parametrize(
    "piece, problem",
    [("/nonexistent/piece.mid", "nonexistent"), ("no_such_piece", "no_such_piece")],
)
def test_score_node_refuses_a_bad_piece_in_one_line(graph, piece, problem):
    result = graph.run("ros2", "run", "piano_score", "score_node", "--ros-args", "-p",
                       f"piece:={piece}")  # fmt: skip
    output = result.stdout + result.stderr
    assert result.returncode != 0
    assert problem in output and "Traceback" not in output, output


def test_realtime_mode_steps_at_20_hz_with_the_held_command(graph, ros_node):
    import time

    from piano_graph.ros_graph import STEP_HISTORY_QOS
    from piano_interfaces.msg import GoalWindow, HandCommand, RewardTerms

    rewards = subscribe(ros_node, RewardTerms, "/piano/reward")
    # with the publisher's history: on a busy machine this may match the score after its
    # first steps, the rewards' subscription the sim before them
    goals = subscribe(ros_node, GoalWindow, "/piano/goal", STEP_HISTORY_QOS)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", "mode:=realtime")
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "mode:=realtime")
    sim.wait_for("realtime mode")
    # the score follows /clock from the episode's start; the sim holds its initial command
    assert ros_node.spin_until(lambda: len(rewards) >= 5, timeout=30), sim.output
    start, first = time.monotonic(), len(rewards)
    ros_node.spin_until(lambda: time.monotonic() - start > 2.0, timeout=3)
    rate = (len(rewards) - first) / (time.monotonic() - start)
    assert 12 < rate < 22, rate  # 20 Hz wall clock, minus scheduling delays on a busy machine
    steps = [r.step for r in rewards]
    assert steps == list(range(steps[0], steps[0] + len(steps)))  # never skips or repeats
    assert {g.step for g in goals} >= set(steps[1:-1])  # the score kept up from /clock
    command_pub = ros_node.create_publisher(HandCommand, "/piano/command", 10)
    assert ros_node.spin_until(lambda: command_pub.get_subscription_count() > 0)
    command_pub.publish(HandCommand(episode=0, step=0, position=[0.0] * 44))
    sim.wait_for("has 44 values, expected 45")
    assert sim.popen.poll() is None

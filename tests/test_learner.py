"""The learner: transitions from the graph's streams, and DroQ from a recorded performance."""

import time
from pathlib import Path

import numpy as np
import pytest

from piano_graph.goal_message import goal_window_message
from piano_score.config import ScoreConfig, load_trajectory

STEPS = 40


def short_trajectory(steps):
    from dataclasses import replace

    twinkle = load_trajectory(ScoreConfig(piece="twinkle"))
    return replace(
        twinkle, keys=twinkle.keys[:steps], sustain=twinkle.sustain[:steps],
        key_fingers=twinkle.key_fingers[:steps], name="twinkle_short",
    )  # fmt: skip


def test_transitions_from_topics_interleaved_in_any_order_equal_the_env_rollout():
    from sensor_msgs.msg import JointState

    from piano_interfaces.msg import EpisodeEvent, HandCommand, KeyboardState, RewardTerms
    from piano_policy.layout import ObservationLayout
    from piano_policy.replay import ReplayBuffer
    from piano_policy.transitions import TransitionAssembler
    from piano_sim.actions import canonical_to_actuator
    from piano_sim.env import make_env

    trajectory = short_trajectory(STEPS)
    env = make_env(trajectory, seed=0)
    physics = env.physics
    layout = ObservationLayout.from_space(env.observation_space)
    replay = ReplayBuffer(layout, 45, capacity=1000)
    assembler = TransitionAssembler(replay, physics.joint_names, physics.ctrl_range)
    rng = np.random.default_rng(0)
    messages, expected = [], {}

    def state(step):
        stamp = divmod(step * 50_000_000, 1_000_000_000)
        joints = JointState(
            name=list(physics.joint_names), position=physics.joint_positions.tolist()
        )
        keyboard = KeyboardState(episode=7, step=step, sustain_state=float(physics.sustain_state))
        keyboard.key_state = physics.key_state.astype(np.float32).tolist()
        for msg in (joints, keyboard):
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
        goal = goal_window_message(trajectory, 7, step, 10)
        return [("joint_state", joints), ("keyboard", keyboard), ("goal", goal)]

    observation, _ = env.reset(seed=0)
    for step in range(STEPS):
        messages += state(step)
        action = rng.uniform(-1, 1, 45).astype(np.float32)
        command = canonical_to_actuator(action.astype(np.float64), physics.ctrl_range)
        messages.append(("command", HandCommand(episode=7, step=step, position=command.tolist())))
        next_observation, reward, terminated, truncated, _ = env.step(action)
        messages.append(("reward", RewardTerms(episode=7, step=step, total=reward)))
        expected[env.flatten(observation).tobytes()] = (
            action,
            reward,
            env.flatten(next_observation),
        )
        observation = next_observation
    assert truncated and not terminated
    messages += state(STEPS)
    messages.append(("episode", EpisodeEvent(event=EpisodeEvent.END, episode=7, step=STEPS)))

    # the topics interleaved at random, each in its order (as DDS delivers a publisher's topic)
    times = rng.permutation(len(messages)).astype(float)
    for stream in {kind for kind, _ in messages}:
        mine = [i for i, (kind, _) in enumerate(messages) if kind == stream]
        times[mine] = np.sort(times[mine])
    for i in np.argsort(times):
        kind, msg = messages[i]
        getattr(assembler, f"add_{kind}")(msg)
    assert (assembler.transitions, assembler.episodes, len(replay)) == (STEPS, 1, STEPS)
    batch = replay.sample(200, np.random.default_rng(1))
    seen = set()
    for obs, action, reward, discount, next_obs in zip(
        batch.obs, batch.action, batch.reward, batch.discount, batch.next_obs
    ):
        want_action, want_reward, want_next = expected[obs.tobytes()]
        assert np.allclose(action, want_action, atol=1e-6)
        assert reward == pytest.approx(want_reward, rel=1e-6) and discount == 1.0
        assert np.array_equal(next_obs, want_next)
        seen.add(obs.tobytes())
    assert len(seen) > STEPS // 2


def test_a_late_recording_still_gives_its_complete_transitions():
    from piano_interfaces.msg import EpisodeEvent
    from piano_policy.layout import ObservationLayout
    from piano_policy.replay import ReplayBuffer
    from piano_policy.transitions import TransitionAssembler
    from piano_sim.env import make_env

    env = make_env(short_trajectory(10), seed=0)
    layout = ObservationLayout.from_space(env.observation_space)
    replay = ReplayBuffer(layout, 45, capacity=100)
    assembler = TransitionAssembler(replay, env.physics.joint_names, env.physics.ctrl_range)
    assembler.add_episode(EpisodeEvent(event=EpisodeEvent.END, episode=0, step=10))
    assembler.flush()  # nothing at all: no transition, no error
    assert assembler.transitions == 0


def wait_for_recorded_episode(bag, steps: int, timeout: float) -> None:
    """Until the bag being recorded holds an episode's START and END and most of its steps."""
    from collections import Counter

    from piano_eval.bag import read_so_far
    from piano_policy.transitions import stream_topics

    topics = stream_topics()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        counts = Counter(m.topic for m in read_so_far(bag, topics))
        per_step = [counts[t] for t in topics if not t.endswith("/episode")]
        if counts["/piano/episode"] >= 2 and min(per_step) >= steps - 3:
            return
        time.sleep(0.1)
    raise AssertionError(f"{bag}: the recorder did not get the episode in {timeout} s")


def short_piece(tmp_path):
    """(MIDI path, steps): twinkle's first 1.5 s."""
    from piano_score.music import export, load_score

    piece = tmp_path / "piece.mid"
    score = load_score("twinkle")
    export(type(score)(notes=[n for n in score.notes if n.offset <= 1.5], sustain=[],
                       name="twinkle_short"), piece)  # fmt: skip
    return piece, len(load_score(str(piece)).trajectory())


def record_performance(graph, piece, steps, bag):
    """Records one episode of a sampling policy node playing ``piece`` to ``bag``."""
    recorder = graph.ros2("run", "piano_eval", "record", "-o", bag, "--flush-interval", "0.1")
    score = graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={piece}")
    player = graph.ros2(
        "run", "piano_policy", "policy_node", "--ros-args", "-p", "deterministic:=false"
    )
    for topic in ("goal", "command"):
        recorder.wait_for(f"recording /piano/{topic}", timeout=60)
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")
    sim.wait_for("1 episode\\(s\\) done", timeout=120)
    # On a loaded machine the recorder may match the sim's topics only now: their publishers'
    # history then still brings it the whole episode. Stop once the bag holds it.
    wait_for_recorded_episode(bag, steps, timeout=60)
    assert recorder.stop() == 0, recorder.output
    for process in (sim, player, score):
        process.stop()
    return bag


def test_learner_node_trains_from_a_recorded_performance(graph, ros_node, tmp_path):
    from std_msgs.msg import String

    from piano_policy.policy import Policy

    piece, steps = short_piece(tmp_path)
    bag = record_performance(graph, piece, steps, tmp_path / "bag")

    from piano_policy.learner_node import CHECKPOINT_QOS

    announced = []
    # with the publisher's history: the learner announces its cloned actor at start-up
    ros_node.create_subscription(String, "/piano/checkpoint", announced.append, CHECKPOINT_QOS)
    follower = graph.ros2(
        "run", "piano_policy", "policy_node", "--ros-args", "-r", "__node:=follower",
        "-p", "follow:=/piano/checkpoint",
    )  # fmt: skip
    follower.wait_for("no checkpoint", timeout=60)
    out = tmp_path / "learner"
    learner = graph.ros2(
        "run", "piano_policy", "learner_node", "--ros-args",
        "-p", f"bags:=[{bag}]", "-p", f"out:={out}", "-p", "max_updates:=30",
        "-p", "checkpoint_interval:=15", "-p", "batch_size:=16", "-p", "warmup:=16",
        # the performance as its own demonstration: cloning, mixed batches, the cloning term
        "-p", f"demonstrations:=[{bag}]", "-p", "bc_updates:=5", "-p", "bc_weight:=60.0",
    )  # fmt: skip
    learner.wait_for(r"5 behaviour-cloning updates done", timeout=120)
    learner.wait_for(r"30 updates done", timeout=120)
    assert learner.wait(timeout=30) == 0, learner.output
    # every step of the recorded episode is one transition (the recording may miss the first)
    transitions = int(learner.wait_for(r"bag: (\d+) transitions").group(1))
    assert steps - 3 <= transitions <= steps, learner.output
    assert ros_node.spin_until(lambda: len(announced) == 3, timeout=10)
    paths = [msg.data for msg in announced]
    assert [Path(path).name for path in paths] == [
        "update_0.pt",  # the cloned actor
        "update_15.pt",
        "update_30.pt",
    ]
    for path in paths + [str(out / "checkpoints" / "last.pt")]:
        Policy.from_checkpoint(path)
    follower.wait_for("now playing .*update_30.pt", timeout=30)


def test_learner_node_names_what_is_wrong_with_a_bag(graph, tmp_path):
    missing = graph.run("ros2", "run", "piano_policy", "learner_node", "--ros-args",
                        "-p", f"bags:=[{tmp_path / 'nothing'}]", timeout=120)  # fmt: skip
    assert missing.returncode != 0
    assert "nothing" in missing.stdout + missing.stderr
    assert "Traceback" not in missing.stdout + missing.stderr


def test_bags_holding_fewer_transitions_than_warmup_are_an_error_not_a_wait(graph, tmp_path):
    piece, steps = short_piece(tmp_path)
    bag = record_performance(graph, piece, steps, tmp_path / "bag")
    alone = graph.run("ros2", "run", "piano_policy", "learner_node", "--ros-args",
                      "-p", f"bags:=[{bag}]", "-p", "warmup:=1000", timeout=120)  # fmt: skip
    assert alone.returncode == 2, alone.stdout + alone.stderr
    assert "fewer than warmup 1000: lower warmup, or learn live too" in alone.stdout
    # with a live graph too, it waits, and says for what
    waiting = graph.ros2(
        "run", "piano_policy", "learner_node", "--ros-args", "-p", f"bags:=[{bag}]",
        "-p", "warmup:=1000", "-p", "live:=true", "-p", "report_interval:=1.0",
        "-p", f"out:={tmp_path / 'learner'}",
    )  # fmt: skip
    transitions = int(waiting.wait_for(r"bag: (\d+) transitions", timeout=60).group(1))
    waiting.wait_for(
        f"waiting for 1000 transitions before the first update; have {transitions} from "
        "1 bag\\(s\\) and 1 graph\\(s\\)",
        timeout=30,
    )


def test_live_learning_stores_every_step_and_holds_the_graph_while_behind(
    graph, ros_node, tmp_path
):
    """Updates in the learner's worker, never in its executor: every step the graph plays
    reaches the replay; with samples_per_insert the hold topic says when it is behind."""
    from std_msgs.msg import Bool

    from piano_policy.learner_node import HOLD_QOS, TOPIC_HOLD

    holds = []
    ros_node.create_subscription(Bool, TOPIC_HOLD, lambda msg: holds.append(msg.data), HOLD_QOS)
    piece, steps = short_piece(tmp_path)
    learner = graph.ros2(
        "run", "piano_policy", "learner_node", "--ros-args", "-p", "live:=true",
        "-p", f"out:={tmp_path / 'learner'}", "-p", "encoder:=mlp", "-p", "hidden_dims:=[32,32]",
        "-p", "batch_size:=8", "-p", "warmup:=8", "-p", "samples_per_insert:=2.0",
        "-p", "rate_tolerance:=4.0", "-p", "checkpoint_interval:=20",
        "-p", "report_interval:=1.0", "-p", "seed:=0",
    )  # fmt: skip
    learner.wait_for("learning live from 1 graph", timeout=60)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={piece}")
    graph.ros2("run", "piano_policy", "policy_node", "--ros-args", "-p", "deterministic:=false",
               "-p", "follow:=/piano/checkpoint")  # fmt: skip
    # the score, the player and the learner listen before the first step
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1",
                     "-p", "wait_for_subscribers:=3")  # fmt: skip
    sim.wait_for("1 episode\\(s\\) done", timeout=120)
    # the graph (whose policy node does not hold) outruns 2 updates per step, then the
    # learner catches up
    assert ros_node.spin_until(lambda: True in holds and holds[-1] is False, timeout=60), holds
    assert holds[0] is False  # latched at start-up
    done = f"published {steps}, received {steps}, stored {steps}, dropped 0"
    learner.wait_for(f"updates for {steps} transitions.*{done}", timeout=60)
    assert learner.stop() == 0
    line = learner.wait_for(f"at exit: (\\d+) updates for {steps} transitions.*{done}")
    # caught up, and never more than the tolerance ahead
    assert 2 * (steps - 8) <= int(line.group(1)) <= 2 * (steps - 8) + 4

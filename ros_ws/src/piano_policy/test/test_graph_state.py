"""The policy's join of the graph's streams when a sim is started again under a running player."""

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from piano_graph.goal_message import goal_window_arrays, goal_window_message
from piano_graph.joining import RecentArrivals
from piano_interfaces.msg import KeyboardState
from piano_policy.graph_state import KEPT_PARTS, ObservationJoiner
from piano_score.config import ScoreConfig, load_trajectory
from piano_sim.hands import joint_names
from piano_sim.observation import RH_JOINTS

NAMES = joint_names()
DT_NS = 50_000_000


@pytest.fixture(scope="module")
def trajectory():
    return load_trajectory(ScoreConfig(piece="twinkle"))


def state(episode, step, stamp_ns, position):
    """The sim's JointState (every joint at `position`) and KeyboardState of one step."""
    joints = JointState(name=list(NAMES), position=[float(position)] * len(NAMES))
    keyboard = KeyboardState(episode=episode, step=step)
    for msg in (joints, keyboard):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return joints, keyboard


def add_goal(joiner, trajectory, episode, step):
    msg = goal_window_message(trajectory, episode, step, 10)
    joiner.add_goal(msg, goal_window_arrays(msg))


def test_recent_arrivals_forget_the_oldest_arrival_not_the_smallest_key():
    recent = RecentArrivals(3)
    for key in (100, 101, 102, 0):
        recent.put(key, str(key))
    assert list(dict(recent.items())) == [101, 102, 0]
    recent.put(101, "again")  # an arrival again is the latest
    recent.put(5, "5")
    assert dict(recent.items()) == {0: "0", 101: "again", 5: "5"}
    assert recent.pop(0) == "0" and 0 not in recent and len(recent) == 2


def test_a_new_sims_states_join_though_their_stamps_are_below_the_old_sims(trajectory):
    joiner = ObservationJoiner(NAMES)
    # the old sim's states published again after their answer: joints nobody asks for
    for step in range(KEPT_PARTS + 6):
        joiner.add_joint_state(state(0, step, (1000 + step) * DT_NS, 0.1)[0])
        assert joiner.ready() == []  # as the node, which asks after every message
    joints, keyboard = state(0, 0, 0, 0.2)  # the new sim starts at stamp 0
    joiner.add_joint_state(joints)
    assert joiner.ready() == []
    joiner.add_keyboard(keyboard)
    assert joiner.ready() == []
    add_goal(joiner, trajectory, 0, 0)
    [(episode, step, observation, joints)] = joiner.ready()
    assert (episode, step) == (0, 0)
    assert np.allclose(observation[RH_JOINTS], 0.2)
    assert joints.dtype == np.float64 and np.allclose(joints, 0.2)


def two_episodes_of_messages(steps, seed):
    """The graph's messages of two episodes of the real env under random commands as (stream,
    message) in the lockstep graph's publication order, stamped as the sim stamps them (sim time
    runs on: episode 0's final state and episode 1's step 0 share a stamp); and the env's flat
    observation of each (episode, step)."""
    from dataclasses import replace

    from piano_interfaces.msg import EpisodeEvent, HandCommand, RewardTerms
    from piano_sim.actions import canonical_to_actuator
    from piano_sim.env import make_env

    twinkle = load_trajectory(ScoreConfig(piece="twinkle"))
    piece = replace(twinkle, keys=twinkle.keys[:steps], sustain=twinkle.sustain[:steps],
                    key_fingers=twinkle.key_fingers[:steps], name="twinkle_short")  # fmt: skip
    env = make_env(piece, seed=0)
    physics = env.physics
    rng = np.random.default_rng(seed)
    messages, expected = [], {}

    def publish_state(episode, step, stamp_ns, observation):
        joints = JointState(name=list(physics.joint_names),
                            position=physics.joint_positions.tolist())  # fmt: skip
        keyboard = KeyboardState(episode=episode, step=step,
                                 sustain_state=float(physics.sustain_state))  # fmt: skip
        keyboard.key_state = physics.key_state.astype(np.float32).tolist()
        for msg in (joints, keyboard):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        goal = goal_window_message(piece, episode, step, 10)
        messages.extend([("joint_state", joints), ("keyboard", keyboard), ("goal", goal)])
        expected[(episode, step)] = env.flatten(observation)

    stamp = 0
    for episode in range(2):
        observation, _ = env.reset(seed=episode)
        publish_state(episode, 0, stamp, observation)
        for step in range(steps):
            action = rng.uniform(-1, 1, 45).astype(np.float32)
            command = canonical_to_actuator(action.astype(np.float64), physics.ctrl_range)
            command = HandCommand(episode=episode, step=step, position=command.tolist())
            messages.append(("command", command))
            observation, reward, terminated, truncated, _ = env.step(action)
            messages.append(("reward", RewardTerms(episode=episode, step=step, total=reward)))
            stamp += DT_NS
            publish_state(episode, step + 1, stamp, observation)
        assert truncated and not terminated
        end = EpisodeEvent(event=EpisodeEvent.END, episode=episode, step=steps)
        messages.append(("episode", end))
    return messages, expected, physics


def received(messages, rng, lag, on_time=()):
    """`messages` as a subscriber may take them: each one up to `lag` messages late (those of
    the streams `on_time` not), every stream still in its order (DDS keeps the order of one
    topic, not across topics)."""
    late = np.array([kind not in on_time for kind, _ in messages])
    times = np.arange(len(messages)) + late * rng.uniform(0, lag, len(messages))
    for stream in {kind for kind, _ in messages}:
        mine = [i for i, (kind, _) in enumerate(messages) if kind == stream]
        times[mine] = np.sort(times[mine])
    return [messages[i] for i in np.argsort(times, kind="stable")]


@pytest.mark.parametrize("seed", range(4))
def test_the_final_state_and_the_next_episodes_first_share_a_stamp_and_both_join(seed):
    from piano_sim.observation import flatten_observation

    messages, expected, physics = two_episodes_of_messages(6, seed)
    joiner = ObservationJoiner(physics.joint_names)
    built = {}
    # any interleaving of the streams
    for kind, msg in received(messages, np.random.default_rng(seed), lag=len(messages)):
        if kind in ("command", "reward", "episode"):
            continue
        if kind == "goal":
            joiner.add_goal(msg, goal_window_arrays(msg))
        else:
            getattr(joiner, f"add_{kind}")(msg)
        for episode, step, observation, _ in joiner.ready():
            built[(episode, step)] = flatten_observation(observation)
    assert built.keys() == expected.keys()  # episode 1's step 0 among them
    for key, observation in expected.items():
        assert np.array_equal(built[key], observation), key


@pytest.mark.parametrize("seed", range(4))
def test_the_learners_assembler_gets_both_episodes_whole(seed):
    from piano_policy.layout import ObservationLayout
    from piano_policy.replay import ReplayBuffer
    from piano_policy.transitions import TransitionAssembler
    from piano_sim.observation import observation_space

    steps = 6
    messages, expected, physics = two_episodes_of_messages(steps, seed)
    layout = ObservationLayout.from_space(observation_space(10, physics.joints_per_hand))
    replay = ReplayBuffer(layout, 45, capacity=100)
    assembler = TransitionAssembler(replay, physics.joint_names, physics.ctrl_range)
    # late by up to two steps' messages (the lockstep sim waits for each command); the episode
    # events in their place: this checks the join of the states, not a late END
    rng = np.random.default_rng(seed)
    for kind, msg in received(messages, rng, lag=10, on_time=("episode",)):
        getattr(assembler, f"add_{kind}")(msg)
    assembler.flush()
    assert (assembler.transitions, assembler.episodes, len(replay)) == (2 * steps, 2, 2 * steps)
    transitions = replay.transitions()
    pairs = [(e, s) for e in range(2) for s in range(steps)]
    for row, (episode, step) in enumerate(pairs):
        assert np.array_equal(transitions.obs[row], expected[(episode, step)]), (episode, step)
        assert np.array_equal(transitions.next_obs[row], expected[(episode, step + 1)])


def delayed(messages, kind, by):
    """`messages` with those of stream `kind` each `by` places later (still in their order, as
    one publisher's topic is delivered)."""
    moved = [i for i, (k, _) in enumerate(messages) if k == kind]
    times = np.arange(len(messages), dtype=float)
    times[moved] += by + 0.5
    return [messages[i] for i in np.argsort(times, kind="stable")]


@pytest.mark.parametrize("late", ["episode", "command", "reward"])
def test_a_late_end_or_command_keeps_every_transition_and_the_terminal_discount(late):
    from piano_policy.layout import ObservationLayout
    from piano_policy.replay import ReplayBuffer
    from piano_policy.transitions import TransitionAssembler
    from piano_sim.observation import observation_space

    steps = 6
    messages, expected, physics = two_episodes_of_messages(steps, 0)
    for kind, msg in messages:
        if kind == "episode" and msg.episode == 0:
            msg.terminated = True  # the last transition of episode 0 must get discount 0
    # episode 0's END (or its last commands, or rewards) arrive after episode 1's first steps
    messages = delayed(messages, late, by=15)
    layout = ObservationLayout.from_space(observation_space(10, physics.joints_per_hand))
    replay = ReplayBuffer(layout, 45, capacity=100)
    assembler = TransitionAssembler(replay, physics.joint_names, physics.ctrl_range)
    for kind, msg in messages:  # live: no flush
        getattr(assembler, f"add_{kind}")(msg)
    assert (assembler.transitions, assembler.episodes, len(replay)) == (2 * steps, 2, 2 * steps)
    assert (assembler.published, assembler.dropped) == (2 * steps, 0)
    transitions = replay.transitions()
    pairs = [(e, s) for e in range(2) for s in range(steps)]
    for row, (episode, step) in enumerate(pairs):
        assert np.array_equal(transitions.obs[row], expected[(episode, step)]), (episode, step)
        assert np.array_equal(transitions.next_obs[row], expected[(episode, step + 1)])
    assert transitions.discount.tolist() == [1.0] * (steps - 1) + [0.0] + [1.0] * steps


def test_steps_without_a_command_cut_the_stream_and_keep_the_steps_around_them():
    from piano_policy.layout import ObservationLayout
    from piano_policy.replay import ReplayBuffer
    from piano_policy.transitions import TransitionAssembler
    from piano_sim.observation import observation_space

    steps = 6
    messages, expected, physics = two_episodes_of_messages(steps, 1)
    lost = {(0, 2), (1, 5)}  # a mid-episode step and an episode's last step
    messages = [
        (k, m) for k, m in messages if not (k == "command" and (m.episode, m.step) in lost)
    ]
    layout = ObservationLayout.from_space(observation_space(10, physics.joints_per_hand))
    replay = ReplayBuffer(layout, 45, capacity=100)
    assembler = TransitionAssembler(replay, physics.joint_names, physics.ctrl_range)
    for kind, msg in messages:
        getattr(assembler, f"add_{kind}")(msg)
    assembler.flush()
    kept = [(e, s) for e in range(2) for s in range(steps) if (e, s) not in lost]
    assert assembler.transitions == len(replay) == len(kept)
    assert (assembler.published, assembler.dropped) == (2 * steps, len(lost))
    assert assembler.missing == {"command": len(lost)}
    transitions = replay.transitions()
    for row, (episode, step) in enumerate(kept):
        assert np.array_equal(transitions.obs[row], expected[(episode, step)]), (episode, step)
        assert np.array_equal(transitions.next_obs[row], expected[(episode, step + 1)])


def test_the_assembler_joins_states_whose_joints_come_far_behind_their_keyboard_states():
    from piano_policy.layout import ObservationLayout
    from piano_policy.replay import ReplayBuffer
    from piano_policy.transitions import TransitionAssembler
    from piano_sim.observation import observation_space

    steps = 60
    messages, expected, physics = two_episodes_of_messages(steps, 2)
    # a backlogged learner: the joint states arrive 100 steps' messages late (a lockstep
    # player's join forgets parts 64 steps old)
    messages = delayed(messages, "joint_state", by=500)
    layout = ObservationLayout.from_space(observation_space(10, physics.joints_per_hand))
    replay = ReplayBuffer(layout, 45, capacity=200)
    assembler = TransitionAssembler(replay, physics.joint_names, physics.ctrl_range)
    for kind, msg in messages:
        getattr(assembler, f"add_{kind}")(msg)
    assert (assembler.transitions, assembler.dropped, len(replay)) == (2 * steps, 0, 2 * steps)
    transitions = replay.transitions()
    pairs = [(e, s) for e in range(2) for s in range(steps)]
    for row, (episode, step) in enumerate(pairs):
        assert np.array_equal(transitions.obs[row], expected[(episode, step)]), (episode, step)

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
    [(episode, step, observation)] = joiner.ready()
    assert (episode, step) == (0, 0)
    assert np.allclose(observation[RH_JOINTS], 0.2)

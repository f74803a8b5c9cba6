"""The shared observation builder, as the policy node uses it with state from topics."""

import numpy as np
import pytest

from piano_sim.errors import ConfigError
from piano_sim.observation import (
    build_observation,
    flatten_observation,
    observation_size,
    observation_space,
)


def test_flat_vector_concatenates_sorted_keys():
    window = np.arange(11 * 89).reshape(11, 89) % 2
    fingering = np.eye(10)[3]
    keys = np.linspace(0, 1, 88)
    rh, lh = np.full(26, 0.25), np.full(26, -0.5)
    observation = build_observation(window, fingering, keys, 0.75, rh, lh)
    flat = flatten_observation(observation)
    assert flat.shape == (1130,) and flat.dtype == np.float32
    expected = np.concatenate([fingering, window.reshape(-1), lh, keys, [0.75], rh])
    np.testing.assert_allclose(flat, expected, rtol=1e-6)
    assert observation_size(observation_space(10, 26)) == 1130


def test_previous_action_and_reward_come_first_and_before_the_right_hand():
    action = np.full(45, 0.1)
    observation = build_observation(
        np.zeros((11, 89)), np.zeros(10), np.zeros(88), 0.0, np.ones(26), np.zeros(26),
        previous_action=action, previous_reward=2.5,
    )  # fmt: skip
    flat = flatten_observation(observation)
    assert flat.shape == (1176,)
    np.testing.assert_allclose(flat[:45], 0.1)
    np.testing.assert_allclose(flat[-27:], [2.5] + [1.0] * 26)
    ranges = np.tile([-1.0, 1.0], (45, 1))
    assert observation_space(10, 26, ranges).contains(observation)


def test_wrong_shapes_are_named():
    parts = dict(fingering=np.zeros(10), key_state=np.zeros(88), sustain_state=0.0,
                 rh_joints=np.zeros(26), lh_joints=np.zeros(26))  # fmt: skip
    with pytest.raises(ConfigError, match="goal window"):
        build_observation(np.zeros(979), **parts)
    with pytest.raises(ConfigError, match="piano/state"):
        build_observation(np.zeros((11, 89)), **{**parts, "key_state": np.zeros(87)})
    with pytest.raises(ConfigError, match="go together"):
        build_observation(np.zeros((11, 89)), **parts, previous_action=np.zeros(45))


def test_the_env_goals_are_the_windows_the_graph_sends():
    """The env's precomputed goals and the score's per-step windows follow one padding rule."""
    from piano_score.music import load_score
    from piano_sim.goal import GoalSequence, goal_window

    trajectory = load_score("twinkle").trajectory()
    lookahead = 10
    goals = GoalSequence(trajectory, lookahead)
    for step in range(len(trajectory) + 1):  # step T sees only the silence after the end
        expected = goal_window(*trajectory.window(step, lookahead))
        np.testing.assert_array_equal(goals.goal(step).window, expected)
        fingering = trajectory.fingering[step] if step < len(trajectory) else np.zeros(10)
        np.testing.assert_array_equal(goals.goal(step).fingering, fingering)


def test_goal_sequence_repeats_the_last_frame_after_the_piece():
    from piano_score.trajectory import NoteTrajectory
    from piano_sim.goal import GoalSequence

    keys = np.zeros((3, 88), bool)
    keys[2, 40] = True
    sequence = GoalSequence(NoteTrajectory(keys=keys, sustain=np.array([0, 0, 1], bool)), 2)
    last, after = sequence.goal(2), sequence.goal(3)
    np.testing.assert_array_equal(after.window, last.window)
    assert after.keys[40] and after.sustain


def test_observation_without_fingering_has_1120_values():
    parts = dict(key_state=np.zeros(88), sustain_state=0.0, rh_joints=np.zeros(26),
                 lh_joints=np.zeros(26))  # fmt: skip
    observation = build_observation(np.zeros((11, 89)), None, **parts)
    assert "fingering" not in observation
    space = observation_space(10, 26, fingering=False)
    assert observation_size(space) == 1120 and space.contains(observation)

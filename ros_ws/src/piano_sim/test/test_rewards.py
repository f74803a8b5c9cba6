"""Reward terms against the worked values of FACTS_ROBOPIANIST.md section 3.3."""

import itertools

import numpy as np
import pytest

from piano_sim import rewards


def one_goal_key(state, key=39, pressed=False):
    goal = np.zeros(88, bool)
    goal[key] = True
    key_state = np.zeros(88)
    key_state[key] = state
    activation = np.zeros(88, bool)
    activation[key] = pressed
    return goal, key_state, activation


@pytest.mark.parametrize(
    "shortfall, closeness", [(0.5, 0.155), (0.1, 0.977), (0.05, 1.0), (0.0, 1.0)]
)
def test_key_press_tolerance(shortfall, closeness):
    goal, state, activation = one_goal_key(1.0 - shortfall)
    reward = rewards.key_press_reward(goal, state, activation)
    assert reward == pytest.approx(0.5 * closeness + 0.5, abs=5e-4)


def test_key_press_loses_half_for_any_wrong_key():
    goal, state, activation = one_goal_key(1.0, pressed=True)
    assert rewards.key_press_reward(goal, state, activation) == pytest.approx(1.0)
    activation[40] = True
    assert rewards.key_press_reward(goal, state, activation) == pytest.approx(0.5)
    silent = np.zeros(88, bool)
    assert rewards.key_press_reward(silent, np.zeros(88), np.zeros(88, bool)) == 0.5
    assert rewards.key_press_reward(silent, state, activation) == 0.0


@pytest.mark.parametrize(
    "goal, down, value",
    [(True, True, 1.0), (False, False, 1.0), (True, False, 2.45e-4), (False, True, 1e-4)],
)
def test_sustain_reward(goal, down, value):
    assert rewards.sustain_reward(goal, down) == pytest.approx(value, rel=0.01)


@pytest.mark.parametrize(
    "distance, closeness", [(0.0, 1.0), (0.01, 1.0), (0.02, 0.977), (0.05, 0.69), (0.11, 0.1)]
)
def test_fingering_tolerance(distance, closeness):
    tips = np.array([[0.0, 0.0, distance], [0.3, 0.0, 0.0]])
    targets = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
    expected = (closeness + 1.0) / 2
    assert rewards.fingering_reward(tips, targets) == pytest.approx(expected, abs=1e-3)
    assert rewards.fingering_reward(np.zeros((0, 3)), np.zeros((0, 3))) == 0.0


def test_energy_is_minus_coef_times_absolute_power():
    force = np.array([1.0, -2.0, 0.5, 0.0])
    velocity = np.array([-3.0, 1.0, 0.0, 4.0])
    assert rewards.energy_reward(force, velocity) == pytest.approx(-5e-3 * (3.0 + 2.0))
    assert rewards.energy_reward(force, velocity, coef=0.1) == pytest.approx(-0.5)


def test_energy_sums_each_hand_then_subtracts_them_in_turn():
    rng = np.random.default_rng(5)
    force, velocity = rng.normal(size=(2, 44)) * 10
    power = np.abs(force) * np.abs(velocity)
    expected = 0.0
    for hand in (power[:22], power[22:]):  # RoboPianist: right hand, then left hand
        expected -= 5e-3 * np.sum(hand)
    assert rewards.energy_reward(force, velocity) == expected


def test_tolerance_is_dm_controls_to_the_last_bit():
    from dm_control.utils.rewards import tolerance

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-2, 2, 1000), [0.0, 0.05, 0.01, 1.0]])
    for upper, margin in [(0.05, 0.5), (0.01, 0.1)]:
        ours = rewards.tolerance(x, upper, margin)
        theirs = tolerance(x, bounds=(0, upper), margin=margin, sigmoid="gaussian")
        np.testing.assert_array_equal(ours, theirs)
        for value in x[:50]:
            assert rewards.tolerance(float(value), upper, margin) == tolerance(
                value, bounds=(0, upper), margin=margin, sigmoid="gaussian"
            )
    # RoboPianist's margins are ten times its bounds
    assert rewards.KEY_PRESS_MARGIN == rewards.KEY_CLOSE_ENOUGH * 10
    assert rewards.FINGER_MARGIN == rewards.FINGER_CLOSE_ENOUGH * 10


def test_ot_fingering_uses_the_optimal_assignment():
    rng = np.random.default_rng(3)
    tips = rng.uniform(-0.1, 0.1, (10, 3))
    targets = rng.uniform(-0.1, 0.1, (3, 3))
    distances = np.linalg.norm(tips[:, None] - targets[None], axis=2)
    # Brute force over every injective finger choice for the three keys.
    best = min(
        itertools.permutations(range(10), 3),
        key=lambda fingers: distances[list(fingers), [0, 1, 2]].sum(),
    )
    expected = rewards.tolerance(distances[list(best), [0, 1, 2]], 0.01, 0.1).mean()
    assert rewards.ot_fingering_reward(tips, targets) == pytest.approx(expected)
    assert rewards.ot_fingering_reward(tips, np.zeros((0, 3))) == 1.0
    # One key: the nearest finger, wherever it is.
    tips[7] = targets[0] + [0.0, 0.0, 0.02]
    assert rewards.ot_fingering_reward(tips, targets[:1]) == pytest.approx(0.977, abs=1e-3)


def test_best_step_scores_three_and_a_half():
    goal, state, activation = one_goal_key(1.0, pressed=True)
    target = np.array([[0.1, 0.2, 0.03]])
    total = (
        rewards.key_press_reward(goal, state, activation)
        + rewards.sustain_reward(True, True)
        + rewards.energy_reward(np.zeros(44), np.ones(44))
        + rewards.fingering_reward(target, target)
        + rewards.forearm_reward(False)
    )
    assert total == pytest.approx(3.5)
    assert rewards.forearm_reward(True) == 0.0

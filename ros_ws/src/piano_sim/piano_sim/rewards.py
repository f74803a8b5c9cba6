"""RoboPianist's reward terms, as functions of arrays read from the simulation.

Each term is bounded: key press [0, 1], sustain [0, 1], energy <= 0, fingering [0, 1],
forearm {0, 0.5}; the best step scores 3.5.

Each term forms its floating-point operations in the order RoboPianist 1.0.10 (and dm_control's
``tolerance``) does, so that it gives the same value to the last bit for the same state.
"""

import numpy as np
from scipy.optimize import linear_sum_assignment

# Gaussian tolerance: 1 inside the bounds, VALUE_AT_MARGIN one margin outside them.
VALUE_AT_MARGIN = 0.1
# A key this close (in normalised travel) to fully down earns the full key-press reward.
KEY_CLOSE_ENOUGH = 0.05
KEY_PRESS_MARGIN = 0.5
SUSTAIN_CLOSE_ENOUGH = 0.05
SUSTAIN_MARGIN = 0.5
FINGER_CLOSE_ENOUGH = 0.01  # m
FINGER_MARGIN = 0.1  # m
ENERGY_PENALTY_COEF = 5e-3
FOREARM_REWARD = 0.5
# The gaussian's scale: exp(-0.5 (1 * scale)^2) = VALUE_AT_MARGIN. numpy's log, sqrt and exp
# throughout, as dm_control's (their SIMD kernels may round otherwise than the math module's).
_GAUSSIAN_SCALE = np.sqrt(-2 * np.log(VALUE_AT_MARGIN))


def tolerance(x, upper: float, margin: float, lower: float = 0.0):
    """1 where ``lower <= x <= upper``, else VALUE_AT_MARGIN ** (d / margin)**2.

    ``d`` is the distance to the nearest bound (dm_control's tolerance, gaussian sigmoid,
    computed as exp(-0.5 (d / margin * scale)^2) in its order). A float gives a float, an
    array an array.
    """
    scalar = isinstance(x, float)
    if scalar and lower <= x <= upper:
        return 1.0
    x = np.asarray(x, dtype=np.float64)
    distance = np.where(x < lower, lower - x, x - upper) / margin
    value = np.exp(-0.5 * (distance * _GAUSSIAN_SCALE) ** 2)
    value = np.where((lower <= x) & (x <= upper), 1.0, value)
    return float(value) if scalar else value


def key_press_reward(
    goal_keys: np.ndarray, key_state: np.ndarray, key_activation: np.ndarray
) -> float:
    """Half for pressing the goal keys fully, half for pressing no other key.

    Args:
        goal_keys: (88,) bool, the keys that should be down.
        key_state: (88,) normalised key angles in [0, 1].
        key_activation: (88,) bool, the keys that are down.
    """
    reward = 0.0
    if goal_keys.any():
        shortfall = 1.0 - key_state[goal_keys]
        reward += 0.5 * float(tolerance(shortfall, KEY_CLOSE_ENOUGH, KEY_PRESS_MARGIN).mean())
    if not (key_activation & ~goal_keys).any():
        reward += 0.5
    return reward


def sustain_reward(goal_sustain: bool, sustain_activation: bool) -> float:
    """Whether the pedal matches its goal, as a tolerance of (goal - actual)."""
    error = float(goal_sustain) - float(sustain_activation)
    return tolerance(error, SUSTAIN_CLOSE_ENOUGH, SUSTAIN_MARGIN)


def energy_reward(
    actuator_force: np.ndarray,
    actuator_velocity: np.ndarray,
    coef: float = ENERGY_PENALTY_COEF,
    num_hands: int = 2,
) -> float:
    """Minus ``coef`` times the summed mechanical power |force| |velocity| of all actuators.

    The actuators are the hands' (right hand first, equal counts); the power is summed per
    hand, and each hand's sum subtracted in turn, as RoboPianist does.
    """
    power = np.abs(actuator_force) * np.abs(actuator_velocity)
    per_hand = len(power) // num_hands
    reward = 0.0
    for start in range(0, num_hands * per_hand, per_hand):
        reward -= coef * float(power[start : start + per_hand].sum())
    return reward


def fingering_reward(fingertips: np.ndarray, key_targets: np.ndarray) -> float:
    """Mean closeness of each annotated fingertip to its key; 0 when no key has a finger.

    Args:
        fingertips: (K, 3) positions of the fingers that should play.
        key_targets: (K, 3) target points of their keys, row for row.
    """
    if len(key_targets) == 0:
        return 0.0
    # One norm per pair, of the key-minus-fingertip vector, as RoboPianist forms them (the
    # batched norm sums the squares in another order).
    distances = np.array([float(np.linalg.norm(target - tip))
                          for tip, target in zip(fingertips, key_targets)])  # fmt: skip
    return float(np.mean(tolerance(distances, FINGER_CLOSE_ENOUGH, FINGER_MARGIN)))


def ot_fingering_reward(fingertips: np.ndarray, key_targets: np.ndarray) -> float:
    """Fingering reward without annotations (RP1M): the closest one-to-one finger assignment.

    Fingers are matched to keys by the Hungarian algorithm on Euclidean distances; the reward
    is the mean closeness over the matched pairs, 1 when no key should be down.

    Args:
        fingertips: (10, 3) positions of all fingertips.
        key_targets: (K, 3) target points of the goal keys.
    """
    if len(key_targets) == 0:
        return 1.0
    offsets = fingertips[:, None, :] - key_targets[None, :, :]
    distances = np.sqrt(np.einsum("fkc,fkc->fk", offsets, offsets))
    if len(key_targets) == 1:
        # One key: the assignment is the nearest finger.
        return tolerance(float(distances.min()), FINGER_CLOSE_ENOUGH, FINGER_MARGIN)
    fingers, keys = linear_sum_assignment(distances)
    closeness = tolerance(distances[fingers, keys], FINGER_CLOSE_ENOUGH, FINGER_MARGIN)
    return float(closeness.mean())


def forearm_reward(forearms_touch: bool) -> float:
    """FOREARM_REWARD unless the two forearms touch."""
    return 0.0 if forearms_touch else FOREARM_REWARD

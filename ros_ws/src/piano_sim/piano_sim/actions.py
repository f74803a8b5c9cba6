"""Action scaling between the policy's canonical [-1, 1] and actuator units (rad, m, 0..1)."""

import numpy as np


def canonical_to_actuator(action: np.ndarray, ctrl_range: np.ndarray) -> np.ndarray:
    """Maps canonical actions linearly onto ``ctrl_range``, clipping them to [-1, 1] first.

    The one conversion of the project: the env, its training wrapper and the policy node all
    call it, so a policy's action gives the same command to the last bit everywhere. It works
    in float64 whatever the action's dtype (a float32 action widens exactly), in the order of
    RoboPianist's CanonicalSpecWrapper: 0.5 (a + 1), times (high - low), plus low.

    Args:
        action: (..., A) canonical actions.
        ctrl_range: (A, 2) lower and upper actuator limits.
    """
    ctrl_range = np.asarray(ctrl_range, dtype=np.float64)
    low, high = ctrl_range[:, 0], ctrl_range[:, 1]
    action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return 0.5 * (action + 1.0) * (high - low) + low


def actuator_to_canonical(command: np.ndarray, ctrl_range: np.ndarray) -> np.ndarray:
    """The inverse of ``canonical_to_actuator`` (without clipping)."""
    low, high = ctrl_range[:, 0], ctrl_range[:, 1]
    return 2.0 * (np.asarray(command) - low) / (high - low) - 1.0

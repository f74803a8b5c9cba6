"""The observation: one builder shared by the env and the policy node, and its flat layout.

Keys and sizes follow RoboPianist (for L = 10 and the full action space, 1130 values; 1176 with
the previous action and reward; without fingering, as for a piece that has none, 10 fewer).
The flat vector concatenates the keys in sorted order: action, fingering, goal,
lh_shadow_hand/joints_pos, piano/state, piano/sustain_state, reward, rh_shadow_hand/joints_pos.
"""

import numpy as np
from gymnasium import spaces

from piano_score.trajectory import NUM_FINGERS, NUM_KEYS
from piano_sim.errors import ConfigError
from piano_sim.goal import GOAL_FRAME_SIZE

ACTION = "action"
FINGERING = "fingering"
GOAL = "goal"
LH_JOINTS = "lh_shadow_hand/joints_pos"
KEY_STATE = "piano/state"
SUSTAIN_STATE = "piano/sustain_state"
REWARD = "reward"
RH_JOINTS = "rh_shadow_hand/joints_pos"


def _vector(name: str, value, size: int) -> np.ndarray:
    array = np.array(value, dtype=np.float32).reshape(-1)
    if array.size != size:
        raise ConfigError(f"observation part {name!r} must have {size} values, got {array.size}")
    return array


def build_observation(
    goal_window: np.ndarray,
    fingering: np.ndarray | None,
    key_state: np.ndarray,
    sustain_state: float,
    rh_joints: np.ndarray,
    lh_joints: np.ndarray,
    previous_action: np.ndarray | None = None,
    previous_reward: float | None = None,
) -> dict[str, np.ndarray]:
    """The observation dict (float32 copies of the inputs, keys in sorted order).

    Args:
        goal_window: (L+1, 89) frames t..t+L (88 keys then sustain).
        fingering: (10,) fingers of frame t; None for an observation without fingering.
        key_state: (88,) normalised key angles in [0, 1].
        sustain_state: the sustain command of the last step (0..1).
        rh_joints: right-hand joint positions in ``PianoPhysics.joint_names`` order (26 or 23).
        lh_joints: left-hand joint positions, same order (26 or 23).
        previous_action: the last command in actuator units, when the observation includes it.
        previous_reward: the last reward; given together with ``previous_action``.
    """
    window = np.asarray(goal_window)
    if window.ndim != 2 or window.shape[1] != GOAL_FRAME_SIZE:
        raise ConfigError(f"goal window must have shape (L+1, 89), got {window.shape}")
    if (previous_action is None) != (previous_reward is None):
        raise ConfigError("previous_action and previous_reward go together")
    observation = {}
    if previous_action is not None:
        observation[ACTION] = np.array(previous_action, dtype=np.float32).reshape(-1)
    if fingering is not None:
        observation[FINGERING] = _vector(FINGERING, fingering, NUM_FINGERS)
    observation[GOAL] = _vector(GOAL, window, window.size)
    observation[LH_JOINTS] = np.array(lh_joints, dtype=np.float32).reshape(-1)
    observation[KEY_STATE] = _vector(KEY_STATE, key_state, NUM_KEYS)
    observation[SUSTAIN_STATE] = _vector(SUSTAIN_STATE, sustain_state, 1)
    if previous_reward is not None:
        observation[REWARD] = _vector(REWARD, previous_reward, 1)
    observation[RH_JOINTS] = np.array(rh_joints, dtype=np.float32).reshape(-1)
    return observation


def flatten_observation(observation: dict[str, np.ndarray]) -> np.ndarray:
    """The flat float32 vector: the dict's values concatenated in sorted key order."""
    return np.concatenate([observation[key] for key in sorted(observation)])


def observation_space(
    n_steps_lookahead: int,
    joints_per_hand: int,
    action_range: np.ndarray | None = None,
    fingering: bool = True,
) -> spaces.Dict:
    """The Dict space of ``build_observation``'s output.

    Args:
        n_steps_lookahead: L.
        joints_per_hand: 26, or 23 with the reduced action space.
        action_range: (A, 2) actuator ranges when the observation includes the previous action
            and reward; None otherwise.
        fingering: whether the observation has the fingering part.
    """

    def unit(size: int) -> spaces.Box:
        return spaces.Box(0.0, 1.0, (size,), np.float32)

    def unbounded(size: int) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (size,), np.float32)

    parts = {
        FINGERING: unit(NUM_FINGERS),
        GOAL: unit((n_steps_lookahead + 1) * GOAL_FRAME_SIZE),
        LH_JOINTS: unbounded(joints_per_hand),
        KEY_STATE: unit(NUM_KEYS),
        SUSTAIN_STATE: unit(1),
        RH_JOINTS: unbounded(joints_per_hand),
    }
    if not fingering:
        del parts[FINGERING]
    if action_range is not None:
        low, high = np.asarray(action_range, dtype=np.float32).T
        parts[ACTION] = spaces.Box(low, high, dtype=np.float32)
        parts[REWARD] = unbounded(1)
    return spaces.Dict(parts)


def observation_size(space: spaces.Dict) -> int:
    """Length of the flat vector of an observation from ``space``."""
    return sum(int(np.prod(part.shape)) for part in space.values())

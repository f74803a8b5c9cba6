"""The goal of one control step (what the agent sees and is scored against) and its sequence."""

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from piano_score.trajectory import NUM_FINGERS, NUM_KEYS, NoteTrajectory
from piano_sim.errors import ConfigError

GOAL_FRAME_SIZE = NUM_KEYS + 1  # 88 keys, then the sustain pedal


@dataclass(frozen=True)
class Goal:
    """The goal at control step t.

    Attributes:
        window: (L+1, 89) float32, frames t..t+L of the piece (88 keys, then sustain), zero past
            the end. Frame 0 is what step t is scored against.
        fingering: (10,) float32 multi-hot of the fingers that play frame t (right thumb..little,
            then left), zero when the fingering is unknown.
        key_fingers: (88,) int8 finger (0..9) of each key of frame t, -1 for none; None when the
            fingering is unknown, which selects the optimal-transport fingering reward.
    """

    window: np.ndarray
    fingering: np.ndarray
    key_fingers: np.ndarray | None = None

    def __post_init__(self):
        window = np.asarray(self.window, dtype=np.float32)
        if window.ndim != 2 or window.shape[1] != GOAL_FRAME_SIZE or window.shape[0] < 1:
            raise ConfigError(f"goal window must have shape (L+1, 89), got {window.shape}")
        fingering = np.asarray(self.fingering, dtype=np.float32)
        if fingering.shape != (NUM_FINGERS,):
            raise ConfigError(f"fingering must have shape (10,), got {fingering.shape}")
        object.__setattr__(self, "window", window)
        object.__setattr__(self, "fingering", fingering)
        if self.key_fingers is not None:
            key_fingers = np.asarray(self.key_fingers, dtype=np.int8)
            if key_fingers.shape != (NUM_KEYS,):
                raise ConfigError(f"key_fingers must have shape (88,), got {key_fingers.shape}")
            object.__setattr__(self, "key_fingers", key_fingers)

    @cached_property
    def keys(self) -> np.ndarray:
        """(88,) bool, the keys that should be down after this step."""
        return self.window[0, :NUM_KEYS] > 0.5

    @property
    def sustain(self) -> bool:
        """Whether the sustain pedal should be down after this step."""
        return bool(self.window[0, NUM_KEYS] > 0.5)


def goal_window(keys: np.ndarray, sustain: np.ndarray) -> np.ndarray:
    """(L+1, 89) float32 goal window from (L+1, 88) key frames and (L+1,) sustain frames."""
    keys = np.asarray(keys, dtype=np.float32)
    sustain = np.asarray(sustain, dtype=np.float32)
    if keys.ndim != 2 or keys.shape[1] != NUM_KEYS or sustain.shape != (len(keys),):
        raise ConfigError(
            f"goal keys must have shape (L+1, 88) and sustain (L+1,), got {keys.shape} and "
            f"{sustain.shape}"
        )
    return np.concatenate([keys, sustain[:, None]], axis=1)


def prepend_silence(trajectory: NoteTrajectory, num_frames: int) -> NoteTrajectory:
    """``trajectory`` preceded by ``num_frames`` frames without notes or sustain."""
    if num_frames <= 0:
        return trajectory
    key_fingers = trajectory.key_fingers
    if key_fingers is not None:
        key_fingers = np.concatenate([np.full((num_frames, NUM_KEYS), -1, np.int8), key_fingers])
    return replace(
        trajectory,
        keys=np.concatenate([np.zeros((num_frames, NUM_KEYS), bool), trajectory.keys]),
        sustain=np.concatenate([np.zeros(num_frames, bool), trajectory.sustain]),
        key_fingers=key_fingers,
    )


def has_fingering(trajectory: NoteTrajectory) -> bool:
    """Whether any note of ``trajectory`` has a known finger."""
    return trajectory.key_fingers is not None and bool((trajectory.key_fingers >= 0).any())


class GoalSequence:
    """The goals of a trajectory for steps 0..T.

    Step T, after the last, repeats step T-1's goal, as RoboPianist keeps its goal (and
    fingering) of frame T-1 for the episode's last observation.
    """

    def __init__(
        self, trajectory: NoteTrajectory, n_steps_lookahead: int, use_fingering: bool = True
    ):
        """Precomputes the padded frames so that each goal is a slice.

        Args:
            trajectory: the piece.
            n_steps_lookahead: L, the number of frames after the current one in each window.
            use_fingering: use the trajectory's fingering if it has one.
        """
        if n_steps_lookahead < 0:
            raise ConfigError(f"n_steps_lookahead must be >= 0, got {n_steps_lookahead}")
        self.n_steps_lookahead = n_steps_lookahead
        self.num_steps = len(trajectory)
        padded_length = self.num_steps + n_steps_lookahead + 1
        self._frames = np.zeros((padded_length, GOAL_FRAME_SIZE), np.float32)
        self._frames[: self.num_steps] = goal_window(trajectory.keys, trajectory.sustain)
        self._fingering = np.zeros((self.num_steps + 1, NUM_FINGERS), np.float32)
        self._key_fingers = None
        if use_fingering and has_fingering(trajectory):
            self._fingering[: self.num_steps] = trajectory.fingering
            self._key_fingers = np.full((self.num_steps + 1, NUM_KEYS), -1, np.int8)
            self._key_fingers[: self.num_steps] = trajectory.key_fingers

    def __len__(self) -> int:
        return self.num_steps

    @property
    def has_fingering(self) -> bool:
        """Whether the goals carry the piece's fingering."""
        return self._key_fingers is not None

    def goal(self, step: int) -> Goal:
        """The goal of control step ``step`` (0..T)."""
        if not 0 <= step <= self.num_steps:
            raise ConfigError(f"step {step} outside the piece's 0..{self.num_steps}")
        step = min(step, max(self.num_steps - 1, 0))
        return Goal(
            window=self._frames[step : step + self.n_steps_lookahead + 1],
            fingering=self._fingering[step],
            key_fingers=None if self._key_fingers is None else self._key_fingers[step],
        )

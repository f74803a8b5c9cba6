"""Episodes played in-process: one runner for every player, and the scores of what it played.

A player is anything with ``act(step, joint_positions) -> command``: the scripted expert
(``piano_expert.expert.Expert``, or its ``ForearmSearch``) as it is, a network through
``piano_policy.network_player.NetworkPlayer``. The commands are in actuator units and applied
as given (``PianoEnv.step_command``), as the graph's simulator applies a HandCommand. An
episode is scored with ``piano_eval.metrics`` frame by frame, as RoboPianist evaluates.
"""

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from piano_eval.metrics import is_applicable, precision_recall_f1

# The names of an episode's scores, in the order tables and CSV files list them.
SCORE_NAMES = tuple(
    f"{part}_{name}" for part in ("key", "sustain") for name in ("precision", "recall", "f1")
)


class Player(Protocol):
    """Plays an episode one control step at a time."""

    def act(self, step: int, joint_positions: np.ndarray) -> np.ndarray:
        """The command (A,) in actuator units of ``step``, from the measured joint positions
        (the env's ``physics.joint_positions``)."""
        ...


@dataclass(frozen=True)
class Episode:
    """What was played in one episode, per step: the keys and the pedal, and their goals.

    Attributes:
        key_activation: (T, 88) bool, keys down after each step.
        sustain_activation: (T,) bool, pedal down after each step.
        goal_keys: (T, 88) bool, the keys each step was scored against.
        goal_sustain: (T,) bool, the pedal each step was scored against.
    """

    key_activation: np.ndarray
    sustain_activation: np.ndarray
    goal_keys: np.ndarray
    goal_sustain: np.ndarray

    def __len__(self) -> int:
        """Steps played."""
        return len(self.goal_keys)

    @property
    def key_scores(self) -> tuple[float, float, float]:
        """Key (precision, recall, F1), means over the steps of the per-step values."""
        return precision_recall_f1(self.goal_keys, self.key_activation)

    @property
    def sustain_scores(self) -> tuple[float, float, float] | None:
        """Sustain pedal (precision, recall, F1), as ``key_scores``; None where the piece never
        asks for the pedal (not applicable, rather than a perfect 1.0)."""
        truth = self.goal_sustain[:, None]
        if not is_applicable(truth):
            return None
        return precision_recall_f1(truth, self.sustain_activation[:, None])

    def scores(self) -> dict[str, float | None]:
        """The six scores by name: key_precision, ..., sustain_f1 (None: not applicable)."""
        values = (*self.key_scores, *(self.sustain_scores or (None,) * 3))
        return dict(zip(SCORE_NAMES, values))


def play_episode(env, player: Player, seed: int | None = None) -> Episode:
    """Plays one full episode of ``env`` (a ``piano_sim.env.PianoEnv``) with ``player``.

    Args:
        env: the environment, built for the player's piece.
        player: what chooses each step's command.
        seed: the reset seed.
    """
    physics = env.physics
    env.reset(seed=seed)
    keys, sustain, goal_keys, goal_sustain = [], [], [], []
    for step in range(env.num_steps):
        command = player.act(step, physics.joint_positions)
        _, _, terminated, truncated, info = env.step_command(command)
        keys.append(info["key_activation"])
        sustain.append(info["sustain_activation"])
        goal_keys.append(info["goal_keys"])
        goal_sustain.append(info["goal_sustain"])
        if terminated or truncated:
            break
    return Episode(
        key_activation=np.array(keys),
        sustain_activation=np.array(sustain),
        goal_keys=np.array(goal_keys),
        goal_sustain=np.array(goal_sustain),
    )

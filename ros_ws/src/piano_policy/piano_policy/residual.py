"""Residual players: a network that corrects the expert's command.

A residual policy plays the command of ``piano_expert.expert.Expert`` at the state the hands
are in, moved by the actor's action in [−1, 1] times ``scale`` in canonical units (1 is half an
actuator's range), clipped to the actuators' ranges (:func:`corrected_command`); ``scale``
bounds how far the network may move a command from the expert's. The actor's mean head starts
at zero (:func:`zero_correction`), so a fresh residual player's deterministic command is the
expert's own, bit for bit, and it plays the expert's F1 before it has learned anything; DroQ
learns the correction from there (as PianoMime's residual RL on top of its IK controller).

The expert is the plan of the piece (``plan``), or the plan with the forearm offsets that
``piano_expert.forearm_search`` finds in one clean episode (``search``): those offsets are kept
in the policy (:class:`Residual`), so every player of the checkpoint, in-process or in the
graph, corrects the same expert.
"""

import math
from dataclasses import dataclass

import numpy as np
import torch

from piano_policy.config import ConfigError
from piano_policy.envs import CanonicalEnv


@dataclass(frozen=True, eq=False)
class Residual:
    """What a residual policy corrects, saved with it."""

    scale: float
    """the largest correction, in canonical units"""
    forearm_offsets: np.ndarray | None = None
    """(T + 1, 2) forearm offsets of the search teacher (m), of its piece; None: the plan"""

    def __post_init__(self):
        if not 0.0 < self.scale <= 2.0:
            raise ConfigError(f"the residual scale must be in (0, 2], got {self.scale}")

    def to_dict(self) -> dict:
        offsets = self.forearm_offsets
        return {
            "scale": float(self.scale),
            "forearm_offsets": None if offsets is None else torch.as_tensor(offsets).clone(),
        }

    @classmethod
    def from_dict(cls, values: dict) -> "Residual":
        offsets = values.get("forearm_offsets")
        return cls(
            float(values["scale"]),
            None if offsets is None else np.asarray(offsets, dtype=np.float64),
        )


def corrected_command(
    expert: np.ndarray, correction: np.ndarray, scale: float, ctrl_range: np.ndarray
) -> np.ndarray:
    """The expert's actuator command (A,) moved by ``scale`` · correction in canonical units,
    clipped to ``ctrl_range`` (A, 2); a correction of 0 leaves the command as it is (MuJoCo
    clips it to the range, as here)."""
    low, high = ctrl_range[:, 0], ctrl_range[:, 1]
    shift = scale * np.clip(np.asarray(correction, np.float64), -1.0, 1.0) * (high - low) / 2
    return np.clip(np.asarray(expert, np.float64) + shift, low, high)


INITIAL_STD = 0.1
"""the pre-tanh standard deviation of a fresh residual's sampled corrections: with scale 0.1,
about 0.01 canonical units (6 mm of forearm travel), where the actor's usual initial std of
about 1 would shake the expert by ten times that while it explores"""


def zero_correction(actor: torch.nn.Module) -> None:
    """Zeroes the actor's mean head, so its deterministic correction is 0 everywhere, and
    starts its exploration at ``INITIAL_STD`` everywhere."""
    with torch.no_grad():
        actor.mean.weight.zero_()
        actor.mean.bias.zero_()
        actor.log_std.weight.zero_()
        actor.log_std.bias.fill_(math.log(INITIAL_STD))


class ExpertBase:
    """The expert of a piece: the command a residual corrects.

    Args:
        trajectory: the piece as the episode plays it (its initial silence prepended).
        physics: a ``piano_sim.physics.PianoPhysics`` of the scene played (read, not stepped).
        forearm_offsets: the search teacher's offsets, or None for the plan.

    Raises:
        ConfigError: offsets for another length of piece.
    """

    def __init__(self, trajectory, physics, forearm_offsets: np.ndarray | None = None):
        from piano_expert.expert import Expert

        self.expert = Expert(trajectory, physics)
        if forearm_offsets is not None:
            if len(forearm_offsets) != len(trajectory) + 1:
                raise ConfigError(
                    f"the residual's forearm offsets are of a piece of {len(forearm_offsets) - 1}"
                    f" steps, this one has {len(trajectory)}: a residual of the search teacher "
                    "corrects its own piece only"
                )
            self.expert.shift_forearms(forearm_offsets)

    def command(self, step: int, joint_positions: np.ndarray) -> np.ndarray:
        """The expert's actuator command (A,) at ``step`` from the joint positions."""
        return self.expert.act(step, joint_positions)


def search_offsets(env, config=None) -> np.ndarray:
    """The forearm offsets ``piano_expert.forearm_search`` finds in one clean episode of
    ``env`` (a ``piano_sim.env.PianoEnv``), seed 0."""
    from piano_eval.episodes import play_episode
    from piano_expert.expert import Expert
    from piano_expert.forearm_search import ForearmSearch

    search = ForearmSearch(Expert(env.task.trajectory, env.physics), env.physics, config)
    play_episode(env, search, seed=0)
    return np.asarray(search.offsets, dtype=np.float64)


class ResidualEnv(CanonicalEnv):
    """The canonical piano env whose actions are corrections of the expert's command.

    Args:
        env: the ``piano_sim.env.PianoEnv``.
        residual: the scale and the expert corrected.
        index: as :class:`~piano_policy.envs.CanonicalEnv`.
    """

    def __init__(self, env, residual: Residual, index: int = 0):
        super().__init__(env, index)
        self.residual = residual
        piano = env.unwrapped
        self.base = ExpertBase(piano.task.trajectory, piano.physics, residual.forearm_offsets)

    def step(self, action):
        piano = self.env.unwrapped
        expert = self.base.command(piano.task.step_index, piano.physics.joint_positions)
        command = corrected_command(expert, action, self.residual.scale, piano.physics.ctrl_range)
        observation, reward, terminated, truncated, info = piano.step_command(command)
        return self._flat(observation), float(reward), terminated, truncated, info

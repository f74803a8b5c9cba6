"""A network policy as a player of ``piano_eval.episodes.play_episode``.

The runner asks every player for ``act(step, joint_positions)``; the network acts on the whole
observation instead, which ``NetworkPlayer`` takes from the env it plays: the one the env's
step returned, flattened (``piano_sim.observation.flatten_observation``), its canonical action
mapped onto the actuators (``piano_sim.actions.canonical_to_actuator``), exactly as
``PianoEnv.step`` applies a canonical action. A residual policy's action corrects the
expert's command of the piece the env plays (``piano_policy.residual.corrected_command``), as
``ResidualEnv`` and the policy node apply it.
"""

import os

import numpy as np

from piano_policy.envs import EnvSpecError
from piano_policy.layout import ObservationLayout
from piano_policy.policy import Policy
from piano_policy.residual import ExpertBase, corrected_command
from piano_sim.actions import canonical_to_actuator
from piano_sim.observation import flatten_observation


class NetworkPlayer:
    """Plays ``env`` with ``policy``, each step's action from the env's current observation.

    Args:
        policy: the network (deterministic: tanh of its mean, as in evaluation).
        env: the ``piano_sim.env.PianoEnv`` that ``play_episode`` plays.
    """

    def __init__(self, policy: Policy, env):
        self.policy = policy
        self.env = env
        self.base = None  # the expert a residual policy corrects
        if policy.residual is not None:
            if env.task.trajectory is None:
                raise EnvSpecError("a residual policy corrects the expert of a piece: none is set")
            offsets = policy.residual.forearm_offsets
            self.base = ExpertBase(env.task.trajectory, env.physics, offsets)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, env, device: str = "cpu") -> "NetworkPlayer":
        """The policy of a checkpoint playing ``env``.

        Raises:
            CheckpointError: unreadable, or made for another observation layout.
        """
        layout = ObservationLayout.from_space(env.observation_space)
        return cls(Policy.from_checkpoint(path, layout=layout, device=device), env)

    def act(self, step: int, joint_positions: np.ndarray) -> np.ndarray:
        """The command (A,) of ``step`` in actuator units.

        The network sees the joints in its observation; ``joint_positions`` are read by a
        residual's expert alone.

        Raises:
            EnvSpecError: ``step`` is not the step the env is at.
        """
        task = self.env.task
        if step != task.step_index:
            raise EnvSpecError(f"asked for step {step}, but the env is at step {task.step_index}")
        observation = flatten_observation(task.observation(task.goal()))
        action = self.policy.act(observation)
        ctrl_range = self.env.physics.ctrl_range
        if self.base is None:
            return canonical_to_actuator(action, ctrl_range)
        expert = self.base.command(step, joint_positions)
        return corrected_command(expert, action, self.policy.residual.scale, ctrl_range)

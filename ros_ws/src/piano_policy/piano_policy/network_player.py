"""A network policy as a player of ``piano_eval.episodes.play_episode``.

The runner asks every player for ``act(step, joint_positions)``; the network acts on the whole
observation instead, which ``NetworkPlayer`` takes from the env it plays: the one the env's
step returned, flattened (``piano_sim.observation.flatten_observation``), its canonical action
mapped onto the actuators (``piano_sim.actions.canonical_to_actuator``), exactly as
``PianoEnv.step`` applies a canonical action.
"""

import os

import numpy as np

from piano_policy.envs import EnvSpecError
from piano_policy.layout import ObservationLayout
from piano_policy.policy import Policy
from piano_sim.actions import canonical_to_actuator
from piano_sim.observation import flatten_observation


class NetworkPlayer:
    """Plays ``env`` with ``policy``, each step's action from the env's current observation.

    Args:
        policy: the network (deterministic: tanh of its mean, as in evaluation).
        env: the ``piano_sim.env.PianoEnv`` that ``play_episode`` plays.
    """

    def __init__(self, policy: Policy, env):
        if policy.residual is not None:
            raise EnvSpecError(
                "a residual policy corrects the expert's commands: play it in a "
                "piano_policy.residual.ResidualEnv (train's evaluation) or the policy node"
            )
        self.policy = policy
        self.env = env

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

        ``joint_positions`` are not read: the network sees the joints in its observation.

        Raises:
            EnvSpecError: ``step`` is not the step the env is at.
        """
        task = self.env.task
        if step != task.step_index:
            raise EnvSpecError(f"asked for step {step}, but the env is at step {task.step_index}")
        observation = flatten_observation(task.observation(task.goal()))
        action = self.policy.act(observation)
        return canonical_to_actuator(action, self.env.physics.ctrl_range)

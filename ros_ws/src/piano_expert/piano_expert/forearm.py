"""The forearm slides of a hand under their position servos, and commands planned for them.

Each slide (forearm_tx along the keyboard, forearm_ty into it) is a mass on a critically
damped spring, the position actuator: it lags its command by about a quarter second, too slow
to follow a melody. The model is linear and MuJoCo integrates it exactly as stepped here
(Euler, joint damping implicit), so commands can be planned ahead that make the slides arrive
in time.
"""

from dataclasses import dataclass

import numpy as np

from piano_sim.hands import FOREARM_TX, FOREARM_TY


@dataclass(frozen=True)
class ForearmDynamics:
    """The two slides (tx, ty) of one hand: mass, servo stiffness, damping, time steps."""

    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    timestep: float
    substeps: int

    @classmethod
    def of(cls, model, side, substeps: int) -> "ForearmDynamics":
        """The slides of hand ``side`` (a ``piano_sim.hands.HandSide``) in ``model``.

        Args:
            model: the compiled scene.
            side: the hand.
            substeps: physics steps per control step.
        """
        names = [f"{side.name}/{side.prefix}{dof}" for dof in (FOREARM_TX, FOREARM_TY)]
        dofs = [model.jnt_dofadr[model.joint(name).id] for name in names]
        return cls(
            mass=model.dof_M0[dofs],
            stiffness=np.array([model.actuator_gainprm[model.actuator(n).id, 0] for n in names]),
            damping=model.dof_damping[dofs],
            timestep=float(model.opt.timestep),
            substeps=substeps,
        )

    def step(self, position, velocity, command) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) (2,) each after one control step holding ``command``."""
        h = self.timestep
        inverse = 1.0 / (self.mass + h * self.damping)  # damping is implicit in MuJoCo's Euler
        for _ in range(self.substeps):
            force = self.stiffness * (command - position) - self.damping * velocity
            velocity = velocity + h * inverse * force
            position = position + h * velocity
        return position, velocity

    def rollout(self, commands: np.ndarray) -> np.ndarray:
        """Positions (S + 1, 2) at the start of each step under ``commands`` (S, 2), from rest
        at zero."""
        positions = np.zeros((len(commands) + 1, 2))
        position, velocity = np.zeros(2), np.zeros(2)
        for step, command in enumerate(commands):
            position, velocity = self.step(position, velocity, command)
            positions[step + 1] = position
        return positions

    def plan(
        self,
        reference: np.ndarray,
        horizon: int,
        lower: np.ndarray,
        upper: np.ndarray,
        regulariser: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Commands that make the slides follow ``reference`` closely, from rest at zero.

        Each step's command, held over the next ``horizon`` steps of the prediction, minimises
        the squared distance to the reference over them (plus ``regulariser`` times its own
        squared distance to the reference at the horizon): the slides start early and are
        driven past the target to get there fast.

        Args:
            reference: (S, 2) where the slides should be at the end of each step.
            horizon: steps looked ahead (at least 1 is used).
            lower: (2,) lowest commands.
            upper: (2,) highest commands.
            regulariser: weight of a command's own distance to the reference, against the
                tracking error.

        Returns:
            The commands (S, 2), and the positions (S + 1, 2) at the start of each step.
        """
        horizon = max(horizon, 1)
        # Positions k = 1..horizon steps ahead respond linearly to the state and the command.
        from_state = np.zeros((horizon, 2, 2))  # [k, (position, velocity), slide]
        for basis in range(2):
            state = [np.zeros(2), np.zeros(2)]
            state[basis] = np.ones(2)
            position, velocity = state
            for k in range(horizon):
                position, velocity = self.step(position, velocity, np.zeros(2))
                from_state[k, basis] = position
        from_command = np.zeros((horizon, 2))
        position, velocity = np.zeros(2), np.zeros(2)
        for k in range(horizon):
            position, velocity = self.step(position, velocity, np.ones(2))
            from_command[k] = position

        num_steps = len(reference)
        padded = np.concatenate([reference, np.repeat(reference[-1:], horizon, axis=0)])
        commands = np.zeros((num_steps, 2))
        positions = np.zeros((num_steps + 1, 2))
        position, velocity = np.zeros(2), np.zeros(2)
        denominator = (from_command**2).sum(axis=0) + regulariser
        for step in range(num_steps):
            ahead = padded[step : step + horizon]
            drift = from_state[:, 0] * position + from_state[:, 1] * velocity
            numerator = (from_command * (ahead - drift)).sum(axis=0)
            numerator += regulariser * padded[step + horizon - 1]
            commands[step] = np.clip(numerator / denominator, lower, upper)
            position, velocity = self.step(position, velocity, commands[step])
            positions[step + 1] = position
        return commands, positions

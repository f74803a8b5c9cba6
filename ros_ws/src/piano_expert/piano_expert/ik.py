"""Inverse kinematics of a Shadow Hand's fingers, in actuator coordinates.

The unknowns are the hand's position-actuator targets (wrist, fingers, thumb, forearm slides),
so a solution is directly a command. A tendon actuator (``A_FFJ0`` drives FFJ1 + FFJ2) is
mapped onto its joints by the minimum-norm split, which for the Shadow Hand's unit coefficients
is J1 = J2 = u / 2: the split the hand settles into when the tendon moves it freely.

The IK places 10 points per hand: the 5 fingertip sites (thumb..little), then the 5 last finger
joints (the origins of the distal phalanges), whose height keeps a curled finger's knuckle off
the keys. Each point has a target box (a point target is a box of size zero) and a weight per
axis. The solver is damped least squares on MuJoCo's Jacobians with a posture prior; the
actuator ranges, intersected with the joint ranges, are box limits handled by an active set.
It works on its own MjData, never on the simulation's.
"""

from dataclasses import dataclass

import mujoco
import numpy as np

from piano_sim.hands import FINGERTIP_BODIES, HAND_SIDES, fingertip_site_name

NUM_TIPS = len(FINGERTIP_BODIES)
NUM_POINTS = 2 * NUM_TIPS
_ACTIVE_SET_PASSES = 3


class IKError(ValueError):
    """Raised when the IK is set up or called with inconsistent names or shapes."""


@dataclass(frozen=True)
class IKConfig:
    """Damped least squares settings."""

    iterations: int = 30
    """Gauss-Newton steps per solve (fewer once every point is within ``tolerance``)."""
    damping: float = 4e-3
    """Levenberg damping added to the normal equations (units of the weighted error, m)."""
    tolerance: float = 2e-4
    """Stop once every weighted point is this close to its target box (m)."""
    max_step: float = 0.3
    """Largest change of one actuator coordinate per iteration (rad or m)."""


def _strip_namespace(name: str) -> str:
    return name.rsplit("/", 1)[-1]


class HandIK:
    """IK of one hand: target boxes for its 10 points to that hand's actuator targets.

    Attributes:
        side: the hand (``piano_sim.hands.HandSide``).
        actuator_names: this hand's actuators in command order.
        command_indices: their positions in the full command.
        lower, upper: (A,) box limits of each actuator coordinate.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        hand_index: int,
        joint_names: tuple[str, ...],
        actuator_names: tuple[str, ...],
        config: IKConfig | None = None,
    ):
        """Indexes ``model`` for hand ``hand_index`` (0 right, 1 left of ``HAND_SIDES``).

        Args:
            model: the compiled scene (read, never modified; a private MjData is made from it).
            hand_index: which hand.
            joint_names: the order of measured joint positions (the physics' ``joint_names``,
                names without namespace).
            actuator_names: the command order (the physics' ``actuator_names``).
            config: solver settings; defaults if None.

        Raises:
            IKError: the names do not match the model.
        """
        if not 0 <= hand_index < len(HAND_SIDES):
            raise IKError(f"hand_index must be 0..{len(HAND_SIDES) - 1}, got {hand_index}")
        self.model = model
        self.data = mujoco.MjData(model)
        self.config = config or IKConfig()
        side = HAND_SIDES[hand_index]
        self.side = side

        joint_ids = {_strip_namespace(model.joint(j).name): j for j in range(model.njnt)}
        actuator_ids = {_strip_namespace(model.actuator(a).name): a for a in range(model.nu)}
        missing = [n for n in joint_names if n not in joint_ids]
        if missing:
            raise IKError(f"joints {missing} are not in the model")
        self._input_qpos = np.array([model.jnt_qposadr[joint_ids[n]] for n in joint_names])

        names = [n for n in actuator_names if n.startswith(side.prefix)]
        if not names or any(n not in actuator_ids for n in names):
            raise IKError(f"actuators of the {side.prefix} hand not found in the model")
        self.actuator_names = tuple(names)
        self.command_indices = np.array([actuator_names.index(n) for n in names])

        # Entries (actuator, qpos address, dof address, coefficient): joint q = coefficient * u.
        entries = []
        lower, upper = [], []
        for index, name in enumerate(names):
            actuator = actuator_ids[name]
            low, high = model.actuator_ctrlrange[actuator]
            target = model.actuator_trnid[actuator, 0]
            if model.actuator_trntype[actuator] == mujoco.mjtTrn.mjTRN_JOINT:
                joints, coefs = [target], np.ones(1)
            elif model.actuator_trntype[actuator] == mujoco.mjtTrn.mjTRN_TENDON:
                start, count = model.tendon_adr[target], model.tendon_num[target]
                joints = list(model.wrap_objid[start : start + count])
                weights = model.wrap_prm[start : start + count]
                coefs = weights / np.dot(weights, weights)
            else:
                raise IKError(f"actuator {name} has an unsupported transmission")
            for joint, coef in zip(joints, coefs, strict=True):
                entries.append((index, model.jnt_qposadr[joint], model.jnt_dofadr[joint], coef))
                if model.jnt_limited[joint]:
                    j_low, j_high = sorted(model.jnt_range[joint] / coef)
                    low, high = max(low, j_low), min(high, j_high)
            lower.append(low)
            upper.append(high)
        self.lower = np.array(lower)
        self.upper = np.array(upper)
        self._act_of_entry = np.array([e[0] for e in entries])
        self._qpos_of_entry = np.array([e[1] for e in entries])
        self._dof_of_entry = np.array([e[2] for e in entries])
        self._coef_of_entry = np.array([e[3] for e in entries])
        # The Jacobian in actuator coordinates is J_u = J_dof[:, dofs] @ basis.
        self._basis = np.zeros((len(entries), len(names)))
        self._basis[np.arange(len(entries)), self._act_of_entry] = self._coef_of_entry
        # A tendon's length is sum_j w_j q_j, with w_j = coef_j / |coef|^2.
        norms = np.zeros(len(names))
        np.add.at(norms, self._act_of_entry, self._coef_of_entry**2)
        self._length_weights = self._coef_of_entry / norms[self._act_of_entry]

        self._sites = np.array(
            [model.site(f"{side.name}/{fingertip_site_name(side, f)}").id for f in range(NUM_TIPS)]
        )
        self._distal_bodies = model.site_bodyid[self._sites]
        self._jacp = np.zeros((3, model.nv))
        self._gain = np.array([model.actuator_gainprm[actuator_ids[n], 0] for n in names])
        # own[tip, a]: actuator a moves fingertip ``tip`` and no other fingertip.
        moves = np.zeros((NUM_TIPS, len(names)), bool)
        for tip, body in enumerate(self._distal_bodies):
            chain = set()
            while body > 0:
                chain.add(body)
                body = model.body_parentid[body]
            for act, qpos in zip(self._act_of_entry, self._qpos_of_entry, strict=True):
                joint = int(np.flatnonzero(model.jnt_qposadr == qpos)[0])
                moves[tip, act] |= model.jnt_bodyid[joint] in chain
        self._own = moves & (moves.sum(axis=0) == 1)

    def index_of(self, name: str) -> int:
        """Position of an actuator (``rh_A_WRJ2``) or joint (``rh_WRJ2``) in the coordinates."""
        for candidate in (name, name.replace("_", "_A_", 1)):
            if candidate in self.actuator_names:
                return self.actuator_names.index(candidate)
        raise IKError(f"{name} is not an actuator of the {self.side.prefix} hand")

    def actuator_coordinates(self, joint_positions: np.ndarray) -> np.ndarray:
        """(A,) actuator coordinates of a pose given as joint positions (``joint_names`` order).

        A tendon actuator's coordinate is its tendon length; all are clipped to the limits.
        """
        joint_positions = np.asarray(joint_positions, dtype=np.float64)
        if joint_positions.shape != self._input_qpos.shape:
            raise IKError(
                f"expected {len(self._input_qpos)} joint positions, got {joint_positions.shape}"
            )
        coordinates = np.zeros(len(self.actuator_names))
        self.data.qpos[self._input_qpos] = joint_positions
        np.add.at(
            coordinates,
            self._act_of_entry,
            self._length_weights * self.data.qpos[self._qpos_of_entry],
        )
        return np.clip(coordinates, self.lower, self.upper)

    def measured_points(self, joint_positions: np.ndarray) -> np.ndarray:
        """(10, 3) points of the pose given as joint positions (``joint_names`` order)."""
        self.data.qpos[self._input_qpos] = joint_positions
        mujoco.mj_kinematics(self.model, self.data)
        return self._points()

    def points(self, coordinates: np.ndarray) -> np.ndarray:
        """(10, 3) points of the pose ``coordinates``: fingertips, then last finger joints."""
        self._pose(coordinates)
        return self._points()

    def fingertips(self, coordinates: np.ndarray) -> np.ndarray:
        """(5, 3) fingertip positions of the pose ``coordinates`` (thumb..little)."""
        return self.points(coordinates)[:NUM_TIPS]

    def force_offsets(self, coordinates: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """(A,) target offsets that make each finger's own servos push with ``forces``.

        The servo of actuator a exerts gain_a * (target_a - coordinate_a), and the generalised
        forces that balance fingertip forces F are J_u^T F: the offsets are J_u^T F / gain.
        Only the joints of the finger itself push: the wrist and forearm carry all fingertips,
        which would drop with them wherever the pushing one did not hold.

        Args:
            coordinates: (A,) the pose.
            forces: (5, 3) world forces each fingertip should exert (N).
        """
        self._pose(coordinates)
        jacobian = np.zeros((3 * NUM_POINTS, len(self.actuator_names)))
        self._jacobian(jacobian)
        offsets = np.zeros(len(self.actuator_names))
        for tip in range(NUM_TIPS):
            torques = jacobian[3 * tip : 3 * tip + 3].T @ forces[tip]
            offsets += np.where(self._own[tip], torques / self._gain, 0.0)
        return offsets

    def _points(self) -> np.ndarray:
        return np.concatenate(
            [self.data.site_xpos[self._sites], self.data.xpos[self._distal_bodies]]
        )

    def _pose(self, coordinates: np.ndarray) -> None:
        self.data.qpos[self._qpos_of_entry] = (
            self._coef_of_entry * np.asarray(coordinates)[self._act_of_entry]
        )
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)

    def _jacobian(self, out: np.ndarray) -> None:
        """Fills ``out`` (30, A) with the points' Jacobian in actuator coordinates."""
        for point in range(NUM_POINTS):
            if point < NUM_TIPS:
                mujoco.mj_jacSite(self.model, self.data, self._jacp, None, self._sites[point])
            else:
                body = self._distal_bodies[point - NUM_TIPS]
                mujoco.mj_jacBody(self.model, self.data, self._jacp, None, body)
            out[3 * point : 3 * point + 3] = self._jacp[:, self._dof_of_entry] @ self._basis

    def solve(
        self,
        targets: np.ndarray,
        weights: np.ndarray,
        initial: np.ndarray,
        *,
        slack: np.ndarray | None = None,
        nominal: np.ndarray | None = None,
        posture_weights: np.ndarray | None = None,
        fixed: np.ndarray | None = None,
    ) -> np.ndarray:
        """Actuator coordinates that bring the points to their targets.

        Args:
            targets: (P, 3) world positions of the first P points (5: the fingertips only,
                10: all).
            weights: (P,) weight of each point's error, or (P, 3) per axis (0 ignores it).
            initial: (A,) warm start, e.g. ``actuator_coordinates`` of the current pose.
            slack: (P, 3) half-widths of a box around each target inside which there is no
                error (a fingertip anywhere over a key's free surface will do); zero if None.
            nominal: (A,) pose the solution is drawn to; ``initial`` if None.
            posture_weights: (A,) strength of that pull per coordinate (a point error in m per
                rad or m); zero if None.
            fixed: (A,) bool, coordinates held at their ``initial`` value.

        Returns:
            (A,) coordinates within ``lower``..``upper``.

        Raises:
            IKError: the arrays have the wrong shapes.
        """
        size = len(self.actuator_names)
        targets = np.asarray(targets, dtype=np.float64)
        count = len(targets)
        if targets.shape not in ((NUM_TIPS, 3), (NUM_POINTS, 3)):
            raise IKError(f"targets must have shape (5, 3) or (10, 3), got {targets.shape}")
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape == (count,):
            weights = np.repeat(weights[:, None], 3, axis=1)
        if weights.shape != (count, 3):
            raise IKError(f"weights must have shape ({count},) or ({count}, 3)")
        slack = np.zeros_like(targets) if slack is None else np.asarray(slack, dtype=np.float64)
        u = np.asarray(initial, dtype=np.float64)
        if u.shape != (size,):
            raise IKError(f"initial must have shape ({size},), got {u.shape}")
        u = np.clip(u, self.lower, self.upper)
        nominal = u.copy() if nominal is None else np.asarray(nominal, dtype=np.float64)
        prior = np.zeros(size) if posture_weights is None else np.square(posture_weights)
        free = np.ones(size, bool) if fixed is None else ~np.asarray(fixed, bool)

        row_weights = np.zeros(3 * NUM_POINTS)
        row_weights[: 3 * count] = np.square(weights).ravel()
        box_low = np.zeros(3 * NUM_POINTS)
        box_high = np.zeros(3 * NUM_POINTS)
        box_low[: 3 * count] = (targets - slack).ravel()
        box_high[: 3 * count] = (targets + slack).ravel()
        checked = row_weights > 0
        jacobian = np.zeros((3 * NUM_POINTS, size))
        regulariser = np.diag(prior) + self.config.damping**2 * np.eye(size)
        for _ in range(self.config.iterations):
            self._pose(u)
            position = self._points().ravel()
            error = np.minimum(np.maximum(position, box_low), box_high) - position
            if np.all(np.abs(error[checked]) < self.config.tolerance):
                break
            self._jacobian(jacobian)
            weighted = jacobian.T * row_weights
            lhs = weighted @ jacobian + regulariser
            rhs = weighted @ error + prior * (nominal - u)
            # A coordinate at a limit that the step would push beyond it leaves the active set,
            # so that the others do its work instead of a step cut short by clipping.
            active = free.copy()
            for _ in range(_ACTIVE_SET_PASSES):
                step = np.zeros(size)
                step[active] = np.linalg.solve(lhs[np.ix_(active, active)], rhs[active])
                blocked = active & (
                    ((u <= self.lower) & (step < 0)) | ((u >= self.upper) & (step > 0))
                )
                if not blocked.any():
                    break
                active &= ~blocked
            step = np.clip(step, -self.config.max_step, self.config.max_step)
            u = np.clip(u + step, self.lower, self.upper)
        return u

"""PianoPhysics: the compiled scene stepped with raw MuJoCo, and its state as numpy arrays.

Index arrays into mjData are computed once, so reading the state after a control step costs a
few fancy-indexing operations. The sustain pedal is not simulated: it is the last command value
(as given, not clipped), down at >= 0.5.

A control step is RoboPianist's (dm_control's legacy step with the Euler integrator): the
substeps, then ``mj_step1``, so that positions, site and geom poses, actuator velocities and
contacts are those of the state after the step when rewards and observations read them
(straight after ``mj_step`` they are 5 ms stale, from the start of the last substep).
"""

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from piano_score.trajectory import NUM_KEYS
from piano_sim.errors import ConfigError
from piano_sim.hands import (
    FINGERTIP_BODIES,
    HAND_SIDES,
    fingertip_site_name,
    forearm_body_name,
    hand_joint_names,
)
from piano_sim.piano import (
    ACTIVATION_THRESHOLD,
    KEY_HALF_SIZE,
    key_geom_name,
    key_joint_name,
)
from piano_sim.scene import SceneConfig, compile_scene

PIANO_NAMESPACE = "piano/"
SUSTAIN = "sustain"
SUSTAIN_RANGE = (0.0, 1.0)
SUSTAIN_THRESHOLD = 0.5
# The fingering reward aims at a point towards the key's front and above its centre.
KEY_TARGET_OFFSET = np.stack(
    [0.35 * KEY_HALF_SIZE[:, 0], np.zeros(NUM_KEYS), 0.5 * KEY_HALF_SIZE[:, 2]], axis=1
)

_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass(frozen=True)
class PhysicsSnapshot:
    """Everything a later control step depends on: MuJoCo's integration state (time,
    positions, velocities, actuator activations, controls, ...), the hand offset of the
    episode and the sustain command."""

    integration_state: np.ndarray
    hand_offset: float
    sustain_state: float
    forearm_y: tuple[float, ...] | None = None
    """The forearm bodies' y (right, left), exact where offsets accumulated; None: rest +
    hand_offset."""


def _strip_namespace(name: str) -> str:
    return name.rsplit("/", 1)[-1]


def substeps(control_timestep: float, physics_timestep: float) -> int:
    """Physics steps per control step; the control timestep must be a multiple."""
    ratio = control_timestep / physics_timestep
    count = round(ratio)
    if count < 1 or abs(ratio - count) > 1e-6:
        raise ConfigError(
            f"control_timestep {control_timestep} is not a multiple of "
            f"physics_timestep {physics_timestep}"
        )
    return count


class PianoPhysics:
    """The piano and two Shadow Hands, stepped one control step at a time.

    Names follow the Menagerie: joints ``rh_WRJ2`` .. ``rh_THJ1``, ``rh_forearm_tx``,
    ``rh_forearm_ty``, then the same with ``lh_``; actuators ``rh_A_WRJ2`` ..
    ``rh_forearm_ty``, ``lh_...``, then ``sustain``. Commands are in actuator units in
    ``actuator_names`` order.

    Attributes:
        model, data: the MuJoCo model (this instance's copy) and data.
        joint_names: hand and forearm joints, right hand first, each in observation order.
        actuator_names: the command's entries; ``ctrl_range`` (A, 2) holds their limits.
        key_state: (88,) normalised key angles in [0, 1], refreshed by every step.
        key_activation: (88,) bool, keys within 0.5 degrees of full travel.
        sustain_state: the last sustain command (0..1).
        key_geom_ids: (88,) geom ids of the keys, in key order.
    """

    def __init__(
        self,
        config: SceneConfig | None = None,
        control_timestep: float = 0.05,
        hand_dir: Path | None = None,
    ):
        """Compiles (once per process) and copies the model.

        Args:
            config: model options; defaults if None.
            control_timestep: seconds per ``step``.
            hand_dir: the Shadow Hand folder; found by ``assets.shadow_hand_dir`` if None.

        Raises:
            AssetsMissingError: the Shadow Hand assets are not available.
            ConfigError: the control timestep is not a multiple of the physics timestep.
        """
        self.config = config or SceneConfig()
        self.control_timestep = control_timestep
        self.n_substeps = substeps(control_timestep, self.config.physics_timestep)
        self.model = compile_scene(self.config, hand_dir)
        self.data = mujoco.MjData(self.model)
        model = self.model

        key_joints = [model.joint(PIANO_NAMESPACE + key_joint_name(k)).id for k in range(NUM_KEYS)]
        self._key_qpos = model.jnt_qposadr[key_joints]
        # The compiled limits (what RoboPianist normalises by), not the Python constants.
        self.key_max_angle = model.jnt_range[key_joints, 1].copy()
        self.key_max_angle.flags.writeable = False
        self.key_geom_ids = np.array(
            [model.geom(PIANO_NAMESPACE + key_geom_name(k)).id for k in range(NUM_KEYS)]
        )

        joints = []
        for side in HAND_SIDES:
            names = hand_joint_names(side, self.config.reduced_action_space)
            joints += [model.joint(f"{side.name}/{name}") for name in names]
        self.joint_names = tuple(_strip_namespace(joint.name) for joint in joints)
        self.joints_per_hand = len(joints) // len(HAND_SIDES)
        self._joint_qpos = np.array([model.jnt_qposadr[joint.id] for joint in joints])
        self._joint_dofs = np.array([model.jnt_dofadr[joint.id] for joint in joints])

        # Compiled actuator order is already right hand, then left hand, each in action order.
        names = [_strip_namespace(model.actuator(i).name) for i in range(model.nu)]
        self.actuator_names = tuple(names) + (SUSTAIN,)
        self.ctrl_range = np.vstack([model.actuator_ctrlrange, SUSTAIN_RANGE])
        self.ctrl_range.flags.writeable = False

        self._fingertip_sites = np.array(
            [model.site(f"{side.name}/{fingertip_site_name(side, finger)}").id
             for side in HAND_SIDES for finger in range(len(FINGERTIP_BODIES))]
        )  # fmt: skip
        self._forearm_bodies = np.array(
            [model.body(f"{side.name}/{forearm_body_name(side)}").id for side in HAND_SIDES]
        )
        self._forearm_rest_y = model.body_pos[self._forearm_bodies, 1].copy()
        # Geom label 1: right forearm, 2: left forearm; a contact whose labels multiply to 2
        # is a forearm-forearm contact.
        self._forearm_label = np.zeros(model.ngeom, np.int8)
        for label, body in enumerate(self._forearm_bodies, start=1):
            self._forearm_label[model.geom_bodyid == body] = label

        self.sustain_state = 0.0
        self.hand_offset = 0.0
        self.reset()

    def reset(self, hand_offset: float = 0.0, accumulate: bool = False) -> None:
        """Back to the initial state, with both forearms shifted by ``hand_offset`` m in y.

        Args:
            hand_offset: the shift from the forearms' rest places.
            accumulate: shift from where the forearms are now instead (RoboPianist 1.0.10's
                ``shift_pose`` on a model kept across resets: offsets add up).
        """
        mujoco.mj_resetData(self.model, self.data)
        if accumulate:
            self.model.body_pos[self._forearm_bodies, 1] += hand_offset
            self.hand_offset += hand_offset
        else:
            self._place_forearms(hand_offset)
        self.sustain_state = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._read_keys()

    def step(self, command: np.ndarray) -> None:
        """Holds ``command`` (actuator units, ``actuator_names`` order) for one control step."""
        self.data.ctrl[:] = command[:-1]  # MuJoCo clamps each control to its ctrlrange
        self.sustain_state = float(command[-1])
        # dm_control's legacy step: mjData already holds mj_step1's (or mj_forward's) results for
        # the current state, so the first substep only finishes with mj_step2, and mj_step1 after
        # the last brings mjData up to date with the new state, at the cost of plain mj_steps.
        mujoco.mj_step2(self.model, self.data)
        if self.n_substeps > 1:
            mujoco.mj_step(self.model, self.data, nstep=self.n_substeps - 1)
        mujoco.mj_step1(self.model, self.data)
        self._read_keys()

    def snapshot(self) -> PhysicsSnapshot:
        """The current state, for ``restore`` on this or another instance of the same scene."""
        state = np.empty(mujoco.mj_stateSize(self.model, _STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, state, _STATE_SPEC)
        forearm_y = tuple(float(y) for y in self.model.body_pos[self._forearm_bodies, 1])
        return PhysicsSnapshot(state, self.hand_offset, self.sustain_state, forearm_y)

    def restore(self, snapshot: PhysicsSnapshot) -> None:
        """Returns to ``snapshot``: the following steps are those that followed it, bit for bit.

        Raises:
            ConfigError: the snapshot is of a scene with another state size.
        """
        size = mujoco.mj_stateSize(self.model, _STATE_SPEC)
        if snapshot.integration_state.shape != (size,):
            raise ConfigError(
                f"snapshot has {snapshot.integration_state.shape} state values, this scene {size}"
            )
        self._place_forearms(snapshot.hand_offset)
        if snapshot.forearm_y is not None:
            self.model.body_pos[self._forearm_bodies, 1] = snapshot.forearm_y
        mujoco.mj_setState(self.model, self.data, snapshot.integration_state, _STATE_SPEC)
        self.sustain_state = snapshot.sustain_state
        mujoco.mj_forward(self.model, self.data)
        self._read_keys()

    def _place_forearms(self, hand_offset: float) -> None:
        """Both forearms' bodies ``hand_offset`` m in y from their rest places."""
        self.model.body_pos[self._forearm_bodies, 1] = self._forearm_rest_y + hand_offset
        self.hand_offset = hand_offset

    def set_state(self, joint_positions: np.ndarray, key_state: np.ndarray) -> None:
        """Poses the hands (``joint_names`` order) and keys (normalised), e.g. to render them."""
        if np.shape(joint_positions) != self._joint_qpos.shape or np.shape(key_state) != (
            NUM_KEYS,
        ):
            raise ConfigError(
                f"expected {len(self._joint_qpos)} joint positions and {NUM_KEYS} key states, "
                f"got {np.shape(joint_positions)} and {np.shape(key_state)}"
            )
        self.data.qpos[self._joint_qpos] = joint_positions
        self.data.qpos[self._key_qpos] = np.asarray(key_state) * self.key_max_angle
        mujoco.mj_forward(self.model, self.data)
        self._read_keys()

    def _read_keys(self) -> None:
        max_angle = self.key_max_angle
        angles = np.minimum(np.maximum(self.data.qpos[self._key_qpos], 0.0), max_angle)
        self.key_state = angles / max_angle
        self.key_activation = max_angle - angles <= ACTIVATION_THRESHOLD

    @property
    def time(self) -> float:
        """Simulated seconds since reset."""
        return float(self.data.time)

    @property
    def sustain_activation(self) -> bool:
        """Whether the sustain pedal is down."""
        return self.sustain_state >= SUSTAIN_THRESHOLD

    @property
    def joint_positions(self) -> np.ndarray:
        """(52,) or (46,) joint positions in ``joint_names`` order (rad, m)."""
        return self.data.qpos[self._joint_qpos]

    @property
    def joint_velocities(self) -> np.ndarray:
        """Joint velocities in ``joint_names`` order (rad/s, m/s)."""
        return self.data.qvel[self._joint_dofs]

    def hand_joint_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Right-hand and left-hand joint positions, each in observation order."""
        positions = self.joint_positions
        return positions[: self.joints_per_hand], positions[self.joints_per_hand :]

    @property
    def fingertip_positions(self) -> np.ndarray:
        """(10, 3) fingertip sites, finger order 0..9 (right thumb..little, left thumb..little)."""
        return self.data.site_xpos[self._fingertip_sites]

    def key_target_positions(self, keys: np.ndarray) -> np.ndarray:
        """(K, 3) points the fingering reward aims at, for key indices ``keys``."""
        return self.data.geom_xpos[self.key_geom_ids[keys]] + KEY_TARGET_OFFSET[keys]

    @property
    def actuator_force(self) -> np.ndarray:
        """(44,) actuator forces of the hands."""
        return self.data.actuator_force

    @property
    def actuator_velocity(self) -> np.ndarray:
        """(44,) actuator velocities of the hands."""
        return self.data.actuator_velocity

    def forearms_touch(self) -> bool:
        """Whether a contact joins the right forearm to the left forearm."""
        if self.data.ncon == 0:
            return False
        labels = self._forearm_label[self.data.contact.geom]
        return bool((labels[:, 0] * labels[:, 1] == 2).any())


def ctrl_range(config: SceneConfig | None = None) -> np.ndarray:
    """(A, 2) actuator ranges of the model for ``config``, sustain last (compiles if needed)."""
    return PianoPhysics(config).ctrl_range

"""The expert's acting: the IK of both hands, posed for the plan's reach and for each step.

Each step, from the measured joint positions, the plan's targets are adjusted to what the hand
does: a finger that is not over its key does not go down (it would press a neighbour), a low
finger lifts before it moves, the thumb descends gradually, and every aim is corrected by the
last measured miss. Each hand's IK is solved from its measured pose, with the forearm where the
plan expects it by the end of the step. A pressing fingertip is then aimed deeper and its own
servos set to push, so that the key goes through its activation threshold. The joint servos
cover only part of their way in a step, so a fingertip coming down onto its key is aimed below
it, and the hand's joints but the thumb's are commanded past their solution. The sustain pedal
follows the score.
"""

import numpy as np

from piano_expert.config import ExpertConfig
from piano_expert.errors import ExpertError
from piano_expert.geometry import (
    BLACK_TOP,
    FINGERS_PER_HAND,
    IS_THUMB,
    KEY_TOP,
    fingers_of,
)
from piano_expert.ik import HandIK
from piano_expert.planning import (
    PRESS,
    RELEASE,
    REST,
    Plan,
    hover_z,
    knuckle_floor,
    press_x_range,
    target_boxes,
)
from piano_score.trajectory import NUM_FINGERS
from piano_sim.hands import FOREARM_TX, FOREARM_TY, HAND_SIDES
from piano_sim.physics import SUSTAIN_RANGE
from piano_sim.piano import IS_BLACK_KEY, KEY_POSITIONS


class IKActor:
    """The two hands' IK with the expert's posture prior: plan reaches and step commands.

    Attributes:
        hands: the two hands' IK (right, left).
        joint_names: the order of the measured joint positions.
        actuator_names: the command order (sustain last).
        resting_y: (10,) where each resting fingertip is across the keyboard, the forearm at
            tx = 0.
    """

    def __init__(self, physics, config: ExpertConfig):
        """Sets up the IK for ``physics``' scene (read, never stepped) and its posture prior.

        Args:
            physics: a ``piano_sim.physics.PianoPhysics``; its ``model``, ``joint_names``,
                ``actuator_names`` and ``ctrl_range`` are read.
            config: the expert's settings.
        """
        self.config = config
        self.joint_names = tuple(physics.joint_names)
        self.actuator_names = tuple(physics.actuator_names)
        self.ctrl_range = np.array(physics.ctrl_range)
        self.hands = [
            HandIK(physics.model, hand, self.joint_names, self.actuator_names, config.ik)
            for hand in range(len(HAND_SIDES))
        ]
        self._forearm = [
            [ik.index_of(ik.side.prefix + dof) for dof in (FOREARM_TX, FOREARM_TY)]
            for ik in self.hands
        ]
        # The thumb's joints, of unequal speeds, would swing it aside; the forearm is planned.
        self._servo_overshoot = []
        for ik, forearm in zip(self.hands, self._forearm, strict=True):
            overshoot = np.full(len(ik.actuator_names), config.servo_overshoot)
            overshoot[["THJ" in name for name in ik.actuator_names]] = 1.0
            overshoot[forearm] = 1.0
            self._servo_overshoot.append(overshoot)
        self._posture_weights = []
        for ik in self.hands:
            weights = np.full(len(ik.actuator_names), config.posture_weight)
            weights[ik.index_of(ik.side.prefix + "WRJ2")] = config.wrist_yaw_posture_weight
            weights[ik.index_of(ik.side.prefix + FOREARM_TY)] = config.forearm_depth_posture_weight
            self._posture_weights.append(weights)
        self._stay_tolerance = np.array(config.stay_tolerance)
        self._descend_tolerance = np.array(config.descend_tolerance)
        self._push_axis_weights = np.array(config.push_axis_weights)
        self._anchor_weights = np.array(config.anchor_weights)
        self._nominal = [self._nominal_pose(hand) for hand in range(len(HAND_SIDES))]
        self.resting_y = np.concatenate(
            [ik.fingertips(pose)[:, 1] for ik, pose in zip(self.hands, self._nominal, strict=True)]
        )

    def forearm_limits(self, hand: int) -> tuple[np.ndarray, np.ndarray]:
        """The lowest and highest forearm (tx, ty) commands of ``hand``."""
        columns = self._forearm[hand]
        return self.hands[hand].lower[columns], self.hands[hand].upper[columns]

    def act(
        self, plan: Plan, frame: int, joint_positions: np.ndarray, sustain: bool
    ) -> np.ndarray:
        """The command of step ``frame`` of ``plan``, from the measured joint positions.

        Args:
            plan: the piece's plan.
            frame: the step, at most the plan's last.
            joint_positions: (J,) the hands' joint positions in ``joint_names`` order.
            sustain: whether the pedal is down.

        Returns:
            (A,) position targets in actuator units, ``actuator_names`` order (sustain last),
            within the actuators' ranges.

        Raises:
            ExpertError: joint positions of the wrong size.
        """
        joint_positions = np.asarray(joint_positions, dtype=np.float64)
        if joint_positions.shape != (len(self.joint_names),):
            raise ExpertError(
                f"expected {len(self.joint_names)} joint positions, got {joint_positions.shape}"
            )
        command = np.zeros(len(self.actuator_names))
        for hand, ik in enumerate(self.hands):
            command[ik.command_indices] = self._act_hand(plan, hand, frame, joint_positions)
        command[-1] = SUSTAIN_RANGE[1] if sustain else SUSTAIN_RANGE[0]
        return np.clip(command, self.ctrl_range[:, 0], self.ctrl_range[:, 1])

    def reach(self, hand: int, state: np.ndarray, key: np.ndarray) -> np.ndarray:
        """The forearm (tx, ty) from which ``hand`` presses all its fingers' keys best.

        Args:
            hand: 0 right, 1 left.
            state: (5,) its fingers' states.
            key: (5,) their keys, -1 for none.
        """
        config = self.config
        fingers = fingers_of(hand)
        resting_y = self.resting_y[fingers]
        with_key = key >= 0
        initial = self._nominal[hand].copy()
        tx = np.mean(KEY_POSITIONS[key[with_key], 1] - resting_y[with_key])
        initial[self._forearm[hand][0]] = tx
        all_state = np.zeros(NUM_FINGERS, np.int8)
        all_key = np.full(NUM_FINGERS, -1)
        all_rest_y = np.zeros(NUM_FINGERS)
        all_state[fingers], all_key[fingers], all_rest_y[fingers] = state, key, resting_y + tx
        boxes = target_boxes(all_state, all_key, all_rest_y, True, config)
        low, high = (box[fingers] for box in boxes)
        weights = np.where(with_key, np.sqrt(self._anchor_weights[state]), 1.0)
        floor = knuckle_floor(np.where(with_key, PRESS, REST), key, config)
        pose = initial
        for _ in range(config.offline_solves):
            pose = self._solve(
                hand, (low + high) / 2, (high - low) / 2, weights, floor, pose, free_forearm=True
            )
        forearm = pose[self._forearm[hand]]
        thumb_key = key[0]
        if thumb_key >= 0 and not IS_BLACK_KEY[thumb_key]:  # a finger with a key is not resting
            # The forearm's line along the keys is at y = tx; the thumb lies on one side of it.
            side = np.sign(resting_y[0])
            inset = (KEY_POSITIONS[thumb_key, 1] - forearm[0]) * side
            if inset < config.thumb_inset:
                forearm[0] = KEY_POSITIONS[thumb_key, 1] - side * config.thumb_inset
        return forearm

    def _act_hand(
        self, plan: Plan, hand: int, frame: int, joint_positions: np.ndarray
    ) -> np.ndarray:
        """The command of one hand's actuators at step ``frame``."""
        config, ik = self.config, self.hands[hand]
        fingers = fingers_of(hand)
        targets = plan.targets[frame, fingers].copy()
        slack = plan.slack[frame, fingers].copy()
        weights = plan.weights[frame, fingers]
        key = plan.key[frame, fingers]
        some_key = np.maximum(key, 0)
        pressing = plan.state[frame, fingers] == PRESS
        tips = ik.measured_points(joint_positions)[:FINGERS_PER_HAND]
        hand_is_thumb = IS_THUMB[:FINGERS_PER_HAND]

        # A pressing finger that is not over its key waits above it: going down, it would
        # press a neighbour.
        black = IS_BLACK_KEY[some_key].astype(int)
        down = tips[:, 2] < KEY_TOP[some_key] + config.down_height
        tolerance = np.where(down, self._stay_tolerance[black], self._descend_tolerance[black])
        off_along = np.abs(tips[:, 0] - targets[:, 0]) - slack[:, 0] > config.along_tolerance
        astray = pressing & ((np.abs(tips[:, 1] - targets[:, 1]) > tolerance) | ~down & off_along)
        hover = hover_z(plan.key[frame], config)[fingers]
        targets[astray, 2] = hover[astray] + config.hover_z_slack / 2
        slack[astray, 2] = config.hover_z_slack / 2
        pressing &= ~astray
        descending = pressing & ~down & hand_is_thumb
        targets[descending, 2] = np.maximum(
            targets[descending, 2], tips[descending, 2] - config.thumb_descent
        )
        # A fingertip coming down onto its key covers only part of the way in a step.
        coming_down = pressing & plan.touch[frame, fingers]
        above = np.maximum(tips[coming_down, 2] - targets[coming_down, 2], 0.0)
        targets[coming_down, 2] -= config.touch_overshoot * above
        # A low fingertip with somewhere else to go lifts before it moves: it would catch on
        # the keys on its way.
        low = tips[:, 2] < BLACK_TOP + config.lift_clearance
        moving = np.abs(tips[:, 1] - targets[:, 1]) > slack[:, 1] + config.move_tolerance
        lift = low & moving & ~pressing
        targets[lift, :2] = tips[lift, :2]
        slack[lift, :2] = 0.0
        correction = config.max_aim_correction
        miss = np.clip(targets[:, :2] - tips[:, :2], -correction, correction)
        targets[key >= 0, :2] += config.aim_feedback * miss[key >= 0]

        on_key = pressing | (plan.state[frame, fingers] == RELEASE)
        floor = knuckle_floor(np.where(on_key, PRESS, REST), key, config)
        measured = ik.actuator_coordinates(joint_positions)
        initial = measured.copy()
        expected = plan.forearm_expected[:, hand]
        # The hand is posed for the end of the step, where the slow forearm will be by then.
        initial[self._forearm[hand]] += expected[frame + 1] - expected[frame]
        solution = self._solve(hand, targets, slack, weights, floor, initial)
        pressing &= ~plan.touch[frame, fingers]
        if pressing.any() and config.push_depth > 0:
            targets[pressing, 2] -= config.push_depth
            slack[pressing, 2] = 0.0
            push_weights = np.where(pressing[:, None], self._push_axis_weights, weights[:, None])
            solution = self._solve(hand, targets, slack, push_weights, floor, solution)
        # The fingers' own servos push harder once on the key; in the air the extra torques
        # would swing the finger aside.
        touching = pressing & down
        if touching.any():
            forces = np.zeros((FINGERS_PER_HAND, 3))
            finger_force = np.where(hand_is_thumb, config.thumb_force, config.finger_force)
            forces[touching, 2] = -finger_force[touching]
            solution += ik.force_offsets(solution, forces)
        # The joints' servos cover only part of the way to their command in a step.
        solution += (self._servo_overshoot[hand] - 1.0) * (solution - measured)
        lag = expected[frame] - measured[self._forearm[hand]]
        solution[self._forearm[hand]] = plan.forearm_command[frame, hand] + (
            config.forearm_feedback * lag
        )
        return solution

    def _solve(
        self, hand, targets, slack, weights, floor, initial, nominal=None, free_forearm=False
    ) -> np.ndarray:
        """The hand's IK for fingertip boxes (5, 3) and knuckle floors (5,).

        Drawn to ``nominal`` (the nominal posture if None); the forearm is held unless
        ``free_forearm``. ``weights`` are per fingertip (5,) or per axis (5, 3).
        """
        config, ik = self.config, self.hands[hand]
        weights = np.asarray(weights, float)
        weights = np.broadcast_to(weights[:, None] if weights.ndim == 1 else weights, (5, 3))
        knuckle_weights = np.zeros((FINGERS_PER_HAND, 3))
        knuckle_weights[1:, 2] = config.knuckle_weight
        knuckles = np.zeros((FINGERS_PER_HAND, 3))
        knuckles[:, 2] = floor + config.knuckle_room / 2
        fixed = np.zeros(len(ik.actuator_names), bool)
        fixed[self._forearm[hand]] = not free_forearm
        knuckle_slack = np.full((FINGERS_PER_HAND, 3), config.knuckle_room / 2)
        return ik.solve(
            np.concatenate([targets, knuckles]),
            np.concatenate([weights, knuckle_weights]),
            initial,
            slack=np.concatenate([slack, knuckle_slack]),
            nominal=self._nominal[hand] if nominal is None else nominal,
            posture_weights=self._posture_weights[hand],
            fixed=fixed,
        )

    def _nominal_pose(self, hand: int) -> np.ndarray:
        """The IK's preferred posture: the seed's, fingertips lifted to their resting height."""
        config, ik = self.config, self.hands[hand]
        seed = np.zeros(len(ik.actuator_names))
        for joint, value in config.seed_posture:
            if ik.side.prefix + "A_" + joint in ik.actuator_names:  # not in the reduced space
                seed[ik.index_of(ik.side.prefix + joint)] = value
        seed[self._forearm[hand][1]] = config.forearm_depth
        targets = ik.fingertips(seed)
        targets[:, 0] = [
            np.mean(press_x_range(False, f == 0, config)) for f in range(FINGERS_PER_HAND)
        ]
        nominal_slack = np.array(config.nominal_slack)
        targets[:, 2] = BLACK_TOP + config.rest_height + nominal_slack[2]
        slack = np.broadcast_to(nominal_slack, targets.shape)
        no_key = np.full(FINGERS_PER_HAND, -1)
        floor = knuckle_floor(np.full(FINGERS_PER_HAND, REST), no_key, config)
        pose = seed
        for _ in range(config.offline_solves):
            pose = self._solve(hand, targets, slack, np.ones(5), floor, pose, nominal=seed)
        return pose

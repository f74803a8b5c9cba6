"""The scripted expert pianist: a fingering-driven plan of fingertip targets, solved by IK.

Planning (once per piece). Each note of the trajectory's fingering becomes a press of its
finger; between presses a finger rests lifted with its hand, hovers over its next key for a
few frames before the press, or, between repeated notes, just lets the key up. For every step
the IK (forearm free) finds where each forearm must be for its fingers' keys, and the forearm
commands are planned on a model of the slides' slow servos so that the hands arrive in time.

Acting (each step, from the measured joint positions). The targets of the step are adjusted
to what the hand does: a finger that is not over its key does not go down (it would press a
neighbour), a low finger lifts before it moves, the thumb descends gradually, and every aim is
corrected by the last measured miss. Each hand's IK is solved from its measured pose, with the
forearm where the plan expects it by the end of the step. A pressing fingertip is then aimed
deeper and its own servos set to push, so that the key goes through its activation threshold.
The joint servos cover only part of their way in a step, so a fingertip coming down onto its
key is aimed below it, and the hand's joints but the thumb's are commanded past their solution.
The sustain pedal follows the score.

Times: the command of step t is scored against frame t of the trajectory; a note of frames
[onset, offset) is touched from step onset - touch_lead, pushed down from onset - press_lead
and let up at offset - release_lead; a key and a finger always get at least one released
step between presses.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from piano_policy.forearm import ForearmDynamics
from piano_policy.ik import HandIK, IKConfig
from piano_score.trajectory import NUM_FINGERS, NUM_KEYS, NoteTrajectory
from piano_sim.hands import FINGERTIP_BODIES, FOREARM_TX, FOREARM_TY, HAND_SIDES
from piano_sim.physics import SUSTAIN_RANGE
from piano_sim.piano import IS_BLACK_KEY, KEY_HALF_SIZE, KEY_POSITIONS

FINGERS_PER_HAND = len(FINGERTIP_BODIES)
_IS_THUMB = np.arange(NUM_FINGERS) % FINGERS_PER_HAND == 0
_HAND_OF_FINGER = np.arange(NUM_FINGERS) // FINGERS_PER_HAND

# Keyboard geometry (m).
_KEY_TOP = KEY_POSITIONS[:, 2] + KEY_HALF_SIZE[:, 2]
_BLACK_TOP = _KEY_TOP[IS_BLACK_KEY].max()
_WHITE_TOP = _KEY_TOP[~IS_BLACK_KEY].max()
_BLACK_KEY_FRONT = (KEY_POSITIONS[IS_BLACK_KEY, 0] + KEY_HALF_SIZE[IS_BLACK_KEY, 0]).max()
_WHITE_KEY_FRONT = (KEY_POSITIONS[:, 0] + KEY_HALF_SIZE[:, 0]).max()

# Where fingertips press along the keys (see press_x_range).
_EDGE_MARGIN = 0.005
_WHITE_PRESS_MARGIN = 0.01
_THUMB_EDGE_MARGIN = 0.015
_FINGER_SHARE = 0.7
_BLACK_PRESS_LENGTH = 0.045
_THUMB_PAD = 0.008  # the thumb's pad lies this far below its fingertip site

# Target boxes. A fingertip over a key keeps to its middle across the keyboard; a resting one
# anywhere near its place in the hand (fingers, thumb): the thumb keeps in front, out of the
# fingers' way.
_KEY_Y_SLACK = 0.001
_REST_Y_SLACK = np.array([0.03, 0.015])
_REST_X_RANGE = np.array([[-0.04, 0.07], [0.045, 0.07]])
_HOVER_Z_SLACK = 0.006
_REST_Z_SLACK = 0.03
# The last finger joints (not the thumb's, which lies flat) keep this high above the keys
# below them: a curled finger's knuckle would press them otherwise.
_KNUCKLE_CLEARANCE = 0.008
_KNUCKLE_ROOM = 1.0
_KNUCKLE_WEIGHT = 1.0

# The guards of act(). A pressing fingertip goes down only this close to its key's middle
# across the keyboard (white, black key) and this close to its box along it; once near the
# key's top (_DOWN_HEIGHT above it) it keeps pressing this far from the middle. A white key
# is pressed as far off its middle as it is held: the fingers, the thumb most, stray across
# the keys by several mm and would wait above their key for steps otherwise.
_DESCEND_TOLERANCE = np.array([0.009, 0.003])
_STAY_TOLERANCE = np.array([0.009, 0.005])
_X_TOLERANCE = 0.01
_DOWN_HEIGHT = 0.008
_LIFT_CLEARANCE = 0.005  # below this height over the black keys a fingertip lifts first
_MAX_AIM_CORRECTION = 0.01
_PUSH_AXIS_WEIGHTS = np.array([3.0, 3.0, 1.0])  # pushing deeper must not slide off the key

# The IK's preferred posture starts from this hovering hand, in actuator coordinates (J0 is
# the J1 + J2 tendon): wrist flexed, fingers curled, thumb turned in under the palm.
_SEED_POSTURE = {
    "WRJ1": 0.3,
    **{
        f"{finger}J{joint}": value
        for finger in ("FF", "MF", "RF", "LF")
        for joint, value in ((3, 0.45), (0, 0.9))
    },
    "THJ5": 0.6,
    "THJ4": 0.5,
    "THJ1": 0.4,
}
_NOMINAL_SLACK = np.array([0.02, 0.003, 0.005])
_POSTURE_WEIGHT = 0.001
_WRIST_YAW_POSTURE_WEIGHT = 0.05
_FOREARM_DEPTH_POSTURE_WEIGHT = 1.0
_OFFLINE_SOLVES = 5  # IK solves run back to back where the plan needs a converged pose

# Finger states of the plan; how much each state's key pulls the forearm and how much the IK
# weighs the fingertip.
_REST, _HOVER, _PRESS, _RELEASE = range(4)
_ANCHOR_WEIGHT = np.array([0.0, 1.0, 2.0, 2.0])
_TIP_WEIGHT = np.array([1.0, 0.3, 1.0, 1.0])


class ExpertError(ValueError):
    """Raised when the expert cannot be built for a trajectory or is called with bad input."""


@dataclass(frozen=True)
class ExpertConfig:
    """Settings of the scripted expert (lengths in m, forces in N, times in control steps)."""

    press_depth: float = 0.006
    """How far below its key's top a pressing finger's fingertip site is placed: about where
    the pressed key's surface is under it."""
    thumb_press_depth: float = -0.004
    """The same for the thumb, which touches the key with the pad below its site."""
    push_depth: float = 0.04
    """How much deeper still a pressing fingertip is aimed once placed, the other fingertips
    kept: the hand, blocked by the key, cannot follow, so its servos push the key down."""
    finger_force: float = 1.0
    """Downward force a finger's own servos add while it presses its key."""
    thumb_force: float = 3.0
    """The same for the thumb, whose reach ends close to the keys."""
    touch_overshoot: float = 0.6
    """Fraction of a touching fingertip's height above its touch target that it is aimed
    lower still: in one step its servos bring it only part of the way down, and from its
    hover it would reach the key a step after the onset."""
    servo_overshoot: float = 1.3
    """The hand joints' commands (not the thumb's or the forearm's) are set this many times
    their way from the measured position to the IK's solution: a joint's servo covers about
    60% of its way in one step, and with 1.3 about 80%. 1 commands the solution itself."""
    hover_height: float = 0.012
    """Height of an approaching fingertip above the black-key tops, whatever its key: its
    middle phalanx would catch on them otherwise."""
    thumb_hover_height: float = 0.012
    """Height of the approaching thumb's pad above its white key's top."""
    thumb_descent: float = 0.008
    """Most the pressing thumb is lowered per step before it reaches its key: its joints, of
    unequal speeds, swing it aside on a fast way down."""
    rest_height: float = 0.015
    """Height of an idle fingertip above the black-key tops."""
    release_lift: float = 0.01
    """How far above its pressed place a fingertip only touches its key: before the onset,
    and to let the key up between repeated notes."""
    approach_frames: int = 3
    """Steps before its press that a fingertip hovers over its key."""
    touch_lead: int = 1
    """Steps before the onset that a finger is brought down onto its key."""
    thumb_touch_lead: int = 2
    """The same for the thumb."""
    press_lead: int = 0
    """Steps before the onset that a finger starts pushing its key down (its servos lag)."""
    thumb_press_lead: int = 1
    """The same for the thumb."""
    release_lead: int = 0
    """Steps before the offset that the lift is commanded."""
    forearm_depth: float = 0.03
    """The forearm_ty the hands prefer: how far they reach in over the keys. Near zero the
    thumb gets down to the keys only at their front edge."""
    forearm_horizon: int = 2
    """Steps ahead the forearm plan looks at where its hand must be."""
    forearm_feedback: float = 1.0
    """Gain on the forearm's measured lag behind its plan, added to its command."""
    aim_feedback: float = 1.0
    """Fraction of a fingertip's measured miss of its target (across and along the keys)
    added to where it is aimed: corrects what the servos leave short."""
    thumb_inset: float = 0.09
    """Least distance along the keyboard from a hand's forearm line to the white key its
    thumb plays: the thumb presses only towards the palm, and gets below a white key's top
    only from this far in (its rest place is 7.8 cm in)."""
    hand_clearance: float = 0.03
    """Least gap along the keyboard between the two hands' innermost fingertips as planned:
    one with a key over its key, a resting one anywhere in its box."""
    ik: IKConfig = field(default_factory=IKConfig)
    """The IK solver's settings."""

    def __post_init__(self):
        """Checks the values."""
        steps = ("approach_frames", "touch_lead", "thumb_touch_lead", "press_lead",
                 "thumb_press_lead", "release_lead")  # fmt: skip
        for name in (*steps, "forearm_horizon"):
            if getattr(self, name) < 0:
                raise ExpertError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("push_depth", "finger_force", "thumb_force", "thumb_descent",
                     "touch_overshoot", "servo_overshoot"):  # fmt: skip
            if getattr(self, name) < 0:
                raise ExpertError(f"{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class Press:
    """One note as a finger plays it.

    ``key`` is pressed by the commands of steps [start, end), those before ``push`` only
    bringing the fingertip down onto the key.
    """

    key: int
    start: int
    push: int
    end: int


def finger_presses(trajectory: NoteTrajectory, config: ExpertConfig) -> list[list[Press]]:
    """Each finger's presses (fingers 0..9) in time order, from the trajectory's fingering.

    A note is a run of frames in which its key is down with one finger. Its press starts
    ``touch_lead`` steps before the onset, the fingertip only touching the key until
    ``press_lead`` steps before it (the thumb's leads for the thumb), and ends
    ``release_lead`` steps early; it starts later or ends earlier where needed so that a key
    and a finger are released for at least one step between presses. Where one finger plays
    two keys at once, the later note wins.

    Raises:
        ExpertError: the trajectory has no fingering, or a note has no finger.
    """
    fingers = trajectory.key_fingers
    if fingers is None:
        raise ExpertError(f"trajectory {trajectory.name!r} has no fingering")
    notes = []  # (onset, offset, key, finger)
    for key in range(NUM_KEYS):
        frames = np.flatnonzero(trajectory.keys[:, key])
        if frames.size == 0:
            continue
        breaks = np.flatnonzero(
            (np.diff(frames) > 1) | (np.diff(fingers[frames, key].astype(int)) != 0)
        )
        for first, last in zip(
            np.concatenate([[0], breaks + 1]), np.append(breaks, frames.size - 1), strict=True
        ):
            finger = int(fingers[frames[first], key])
            if finger < 0:
                raise ExpertError(
                    f"trajectory {trajectory.name!r}: key {key} at frame {frames[first]} has "
                    "no finger"
                )
            notes.append((int(frames[first]), int(frames[last]) + 1, key, finger))
    notes.sort()
    by_finger: list[list[list[int]]] = [[] for _ in range(NUM_FINGERS)]  # [key, start, push, end]
    last_of_key: dict[int, list[int]] = {}
    for onset, offset, key, finger in notes:
        thumb = _IS_THUMB[finger]
        start = max(0, onset - (config.thumb_touch_lead if thumb else config.touch_lead))
        push = max(0, onset - (config.thumb_press_lead if thumb else config.press_lead))
        for previous in (
            (by_finger[finger][-1] if by_finger[finger] else None),
            last_of_key.get(key),
        ):
            if previous is None or previous[3] < start:
                continue
            start = max(start, previous[3] + 1)
            if start > onset:  # no room before the onset: the earlier press gives way
                start = onset
                previous[3] = max(previous[2] + 1, onset - 1)
        press = [key, start, max(push, start), max(offset - config.release_lead, onset + 1)]
        by_finger[finger].append(press)
        last_of_key[key] = press
    return [[Press(*press) for press in finger] for finger in by_finger]


def press_x_range(black: bool, thumb: bool) -> tuple[float, float]:
    """The x interval in which a fingertip site presses a key (x grows towards the player).

    Black keys are pressed along their front half, where the spring needs less force. White
    keys are pressed in front of the black keys, clear of them: the fingers on the back part
    of that space, the thumb on the front part, where it reaches down and passes under the
    fingers; its pad lies behind its site, so it keeps further from the key's front edge.
    """
    if black:
        return (_BLACK_KEY_FRONT - _BLACK_PRESS_LENGTH, _BLACK_KEY_FRONT - _EDGE_MARGIN)
    back = _BLACK_KEY_FRONT + _WHITE_PRESS_MARGIN
    front = _WHITE_KEY_FRONT - _THUMB_EDGE_MARGIN
    split = back + _FINGER_SHARE * (front - back)
    return (split, front) if thumb else (back, split)


def finger_states(
    presses: list[list[Press]], num_steps: int, config: ExpertConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(num_steps, 10) state, key and touch of every finger from its presses (see ``Plan``)."""
    state = np.full((num_steps, NUM_FINGERS), _REST, np.int8)
    key = np.full((num_steps, NUM_FINGERS), -1, np.int16)
    touch = np.zeros((num_steps, NUM_FINGERS), bool)
    for finger, finger_presses_ in enumerate(presses):
        free_from, previous_key = 0, -1
        for press in finger_presses_:
            if press.start >= num_steps:
                break
            hover = max(free_from, press.start - config.approach_frames)
            repeated = press.key == previous_key and hover == free_from
            state[hover : press.start, finger] = _RELEASE if repeated else _HOVER
            state[press.start : press.end, finger] = _PRESS
            touch[press.start : press.push, finger] = True
            key[hover : press.end, finger] = press.key
            free_from, previous_key = press.end, press.key
    return state, key, touch


@dataclass(frozen=True)
class Plan:
    """Per-step fingertip targets and forearm commands of a piece, for steps 0..T.

    Step T, after the last frame, lifts every finger. Fingers are in trajectory order (0..4
    the right hand thumb..little, 5..9 the left).

    Attributes:
        state: (T + 1, 10) what each finger does: 0 rest, 1 hover over its next key, 2 press
            it, 3 let it up between repeated notes.
        key: (T + 1, 10) the key of states 1 to 3, -1 at rest.
        touch: (T + 1, 10) bool, a press before it pushes: the fingertip touches the key.
        targets: (T + 1, 10, 3) middles of the fingertip target boxes; a resting fingertip's
            goes with the expected forearm.
        slack: (T + 1, 10, 3) half-widths of those boxes.
        weights: (T + 1, 10) IK weight of each fingertip.
        forearm_command: (T + 1, 2, 2) the planned forearm (tx, ty) command of each hand.
        forearm_expected: (T + 2, 2, 2) where the forearm is expected at the start of each step
            under those commands.
    """

    state: np.ndarray
    key: np.ndarray
    touch: np.ndarray
    targets: np.ndarray
    slack: np.ndarray
    weights: np.ndarray
    forearm_command: np.ndarray
    forearm_expected: np.ndarray


class Expert:
    """Plays a fingered trajectory with the two Shadow Hands by planned fingertips and IK.

    ``act`` needs only what travels on the graph's topics besides the trajectory: the step
    index and the measured joint positions. It is deterministic.

    Attributes:
        plan: the whole piece's targets and forearm commands.
        presses: each finger's presses (``finger_presses``).
        hands: the two hands' IK (right, left).
    """

    def __init__(self, trajectory: NoteTrajectory, physics, config: ExpertConfig | None = None):
        """Plans the piece (about 0.1 s per second of music).

        Args:
            trajectory: the piece as the episode plays it (with any initial silence of the
                task prepended), with fingering: e.g. ``Score.trajectory()``, whose
                "annotated" fingering plans what the score lacks.
            physics: a ``piano_sim.physics.PianoPhysics`` of the scene that will be played;
                its ``model``, ``joint_names``, ``actuator_names``, ``ctrl_range`` and
                ``n_substeps`` are read, nothing is stepped or changed. The forearm plan
                assumes the hands where the model has them now (no random hand offset yet).
            config: the expert's settings; defaults if None.

        Raises:
            ExpertError: the trajectory has no fingering or a note has no finger.
        """
        self.config = config or ExpertConfig()
        self.trajectory = trajectory
        self.joint_names = tuple(physics.joint_names)
        self.actuator_names = tuple(physics.actuator_names)
        self.ctrl_range = np.array(physics.ctrl_range)
        self.hands = [
            HandIK(physics.model, hand, self.joint_names, self.actuator_names, self.config.ik)
            for hand in range(len(HAND_SIDES))
        ]
        self._forearm = [
            [ik.index_of(ik.side.prefix + dof) for dof in (FOREARM_TX, FOREARM_TY)]
            for ik in self.hands
        ]
        # The thumb's joints, of unequal speeds, would swing it aside; the forearm is planned.
        self._servo_overshoot = []
        for ik, forearm in zip(self.hands, self._forearm, strict=True):
            overshoot = np.full(len(ik.actuator_names), self.config.servo_overshoot)
            overshoot[["THJ" in name for name in ik.actuator_names]] = 1.0
            overshoot[forearm] = 1.0
            self._servo_overshoot.append(overshoot)
        self._posture_weights = []
        for ik in self.hands:
            weights = np.full(len(ik.actuator_names), _POSTURE_WEIGHT)
            weights[ik.index_of(ik.side.prefix + "WRJ2")] = _WRIST_YAW_POSTURE_WEIGHT
            weights[ik.index_of(ik.side.prefix + FOREARM_TY)] = _FOREARM_DEPTH_POSTURE_WEIGHT
            self._posture_weights.append(weights)
        self._nominal = [self._nominal_pose(hand) for hand in range(len(HAND_SIDES))]
        self._resting_y = np.concatenate(
            [ik.fingertips(pose)[:, 1] for ik, pose in zip(self.hands, self._nominal, strict=True)]
        )
        self.presses = finger_presses(trajectory, self.config)
        self._forearm_dynamics = [
            ForearmDynamics.of(physics.model, side, physics.n_substeps) for side in HAND_SIDES
        ]
        self._first_plan = self._plan(self._forearm_dynamics)
        self.plan = self._first_plan

    def __len__(self) -> int:
        """Steps of the piece."""
        return len(self.trajectory)

    def shift_forearms(self, offsets: np.ndarray) -> None:
        """Adds ``offsets`` (T + 1, 2), in m, to the two hands' forearm_tx commands of the plan
        as first made, and predicts the forearms under them; the fingertip targets stay.

        Raises:
            ExpertError: the offsets are not one (right, left) pair per step of the plan.
        """
        offsets = np.asarray(offsets, dtype=np.float64)
        first = self._first_plan
        if offsets.shape != first.forearm_command.shape[:2]:
            raise ExpertError(
                f"expected forearm offsets of shape {first.forearm_command.shape[:2]}, "
                f"got {offsets.shape}"
            )
        command = first.forearm_command.copy()
        command[:, :, 0] += offsets
        expected = np.stack(
            [dynamics.rollout(command[:, hand]) for hand, dynamics in
             enumerate(self._forearm_dynamics)], axis=1
        )  # fmt: skip
        self.plan = replace(first, forearm_command=command, forearm_expected=expected)

    def act(self, step: int, joint_positions: np.ndarray) -> np.ndarray:
        """The command of control step ``step``, from the measured joint positions.

        Args:
            step: the control step (frame of the trajectory) about to be played; past the end
                of the piece the hands lift and wait.
            joint_positions: (J,) the hands' joint positions in ``joint_names`` order.

        Returns:
            (A,) position targets in actuator units, ``actuator_names`` order (sustain last).

        Raises:
            ExpertError: a negative step or joint positions of the wrong size.
        """
        joint_positions = np.asarray(joint_positions, dtype=np.float64)
        if joint_positions.shape != (len(self.joint_names),):
            raise ExpertError(
                f"expected {len(self.joint_names)} joint positions, got {joint_positions.shape}"
            )
        if step < 0:
            raise ExpertError(f"step must be >= 0, got {step}")
        frame = min(step, len(self.plan.state) - 1)
        command = np.zeros(len(self.actuator_names))
        for hand, ik in enumerate(self.hands):
            command[ik.command_indices] = self._act_hand(hand, frame, joint_positions)
        sustain = step < len(self.trajectory) and self.trajectory.sustain[step]
        command[-1] = SUSTAIN_RANGE[1] if sustain else SUSTAIN_RANGE[0]
        return np.clip(command, self.ctrl_range[:, 0], self.ctrl_range[:, 1])

    def _act_hand(self, hand: int, frame: int, joint_positions: np.ndarray) -> np.ndarray:
        """The command of one hand's actuators at step ``frame``."""
        config, plan, ik = self.config, self.plan, self.hands[hand]
        fingers = _fingers_of(hand)
        targets = plan.targets[frame, fingers].copy()
        slack = plan.slack[frame, fingers].copy()
        weights = plan.weights[frame, fingers]
        key = plan.key[frame, fingers]
        some_key = np.maximum(key, 0)
        pressing = plan.state[frame, fingers] == _PRESS
        tips = ik.measured_points(joint_positions)[:FINGERS_PER_HAND]

        # A pressing finger that is not over its key waits above it: going down, it would
        # press a neighbour.
        black = IS_BLACK_KEY[some_key].astype(int)
        down = tips[:, 2] < _KEY_TOP[some_key] + _DOWN_HEIGHT
        tolerance = np.where(down, _STAY_TOLERANCE[black], _DESCEND_TOLERANCE[black])
        off_along = np.abs(tips[:, 0] - targets[:, 0]) - slack[:, 0] > _X_TOLERANCE
        astray = pressing & ((np.abs(tips[:, 1] - targets[:, 1]) > tolerance) | ~down & off_along)
        targets[astray, 2] = self._hover_z(plan.key[frame])[fingers][astray] + _HOVER_Z_SLACK / 2
        slack[astray, 2] = _HOVER_Z_SLACK / 2
        pressing &= ~astray
        descending = pressing & ~down & _IS_THUMB[:FINGERS_PER_HAND]
        targets[descending, 2] = np.maximum(
            targets[descending, 2], tips[descending, 2] - config.thumb_descent
        )
        # A fingertip coming down onto its key covers only part of the way in a step.
        coming_down = pressing & plan.touch[frame, fingers]
        above = np.maximum(tips[coming_down, 2] - targets[coming_down, 2], 0.0)
        targets[coming_down, 2] -= config.touch_overshoot * above
        # A low fingertip with somewhere else to go lifts before it moves: it would catch on
        # the keys on its way.
        low = tips[:, 2] < _BLACK_TOP + _LIFT_CLEARANCE
        moving = np.abs(tips[:, 1] - targets[:, 1]) > slack[:, 1] + _DESCEND_TOLERANCE[0]
        lift = low & moving & ~pressing
        targets[lift, :2] = tips[lift, :2]
        slack[lift, :2] = 0.0
        miss = np.clip(targets[:, :2] - tips[:, :2], -_MAX_AIM_CORRECTION, _MAX_AIM_CORRECTION)
        targets[key >= 0, :2] += config.aim_feedback * miss[key >= 0]

        on_key = pressing | (plan.state[frame, fingers] == _RELEASE)
        floor = self._knuckle_floor(np.where(on_key, _PRESS, _REST), key)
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
            push_weights = np.where(pressing[:, None], _PUSH_AXIS_WEIGHTS, weights[:, None])
            solution = self._solve(hand, targets, slack, push_weights, floor, solution)
        # The fingers' own servos push harder once on the key; in the air the extra torques
        # would swing the finger aside.
        touching = pressing & down
        if touching.any():
            forces = np.zeros((FINGERS_PER_HAND, 3))
            finger_force = np.where(_IS_THUMB[:FINGERS_PER_HAND], config.thumb_force,
                                    config.finger_force)  # fmt: skip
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
        ik = self.hands[hand]
        weights = np.asarray(weights, float)
        weights = np.broadcast_to(weights[:, None] if weights.ndim == 1 else weights, (5, 3))
        knuckle_weights = np.zeros((FINGERS_PER_HAND, 3))
        knuckle_weights[1:, 2] = _KNUCKLE_WEIGHT
        knuckles = np.zeros((FINGERS_PER_HAND, 3))
        knuckles[:, 2] = floor + _KNUCKLE_ROOM / 2
        fixed = np.zeros(len(ik.actuator_names), bool)
        fixed[self._forearm[hand]] = not free_forearm
        return ik.solve(
            np.concatenate([targets, knuckles]),
            np.concatenate([weights, knuckle_weights]),
            initial,
            slack=np.concatenate([slack, np.full((FINGERS_PER_HAND, 3), _KNUCKLE_ROOM / 2)]),
            nominal=self._nominal[hand] if nominal is None else nominal,
            posture_weights=self._posture_weights[hand],
            fixed=fixed,
        )

    def _nominal_pose(self, hand: int) -> np.ndarray:
        """The IK's preferred posture: the seed's, fingertips lifted to their resting height."""
        ik = self.hands[hand]
        seed = np.zeros(len(ik.actuator_names))
        for joint, value in _SEED_POSTURE.items():
            if ik.side.prefix + "A_" + joint in ik.actuator_names:  # not in the reduced space
                seed[ik.index_of(ik.side.prefix + joint)] = value
        seed[self._forearm[hand][1]] = self.config.forearm_depth
        targets = ik.fingertips(seed)
        targets[:, 0] = [np.mean(press_x_range(False, f == 0)) for f in range(FINGERS_PER_HAND)]
        targets[:, 2] = _BLACK_TOP + self.config.rest_height + _NOMINAL_SLACK[2]
        slack = np.broadcast_to(_NOMINAL_SLACK, targets.shape)
        no_key = np.full(FINGERS_PER_HAND, -1)
        floor = self._knuckle_floor(np.full(FINGERS_PER_HAND, _REST), no_key)
        pose = seed
        for _ in range(_OFFLINE_SOLVES):
            pose = self._solve(hand, targets, slack, np.ones(5), floor, pose, nominal=seed)
        return pose

    def _knuckle_floor(self, state: np.ndarray, key: np.ndarray) -> np.ndarray:
        """Height each finger's last joint keeps above (white keys if on one, else black)."""
        on_white = (state == _PRESS) & ~IS_BLACK_KEY[np.maximum(key, 0)]
        return np.where(on_white, _WHITE_TOP, _BLACK_TOP) + _KNUCKLE_CLEARANCE

    def _hover_z(self, key: np.ndarray) -> np.ndarray:
        """(..., 10) height of a fingertip hovering over ``key`` (..., 10)."""
        some_key = np.maximum(key, 0)
        return np.where(
            _IS_THUMB & ~IS_BLACK_KEY[some_key],
            _KEY_TOP[some_key] + _THUMB_PAD + self.config.thumb_hover_height,
            _BLACK_TOP + self.config.hover_height,
        )

    def _boxes(self, state, key, rest_y, reach: bool) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners (..., 10, 3) of the fingertip target boxes.

        Args:
            state: (..., 10) the fingers' states.
            key: (..., 10) their keys.
            rest_y: (..., 10) where resting fingertips go along the keyboard.
            reach: every finger with a key is placed pressing it (to find where the forearm
                must be), not as its state says.
        """
        config = self.config
        thumb = np.broadcast_to(_IS_THUMB, state.shape).astype(int)
        has_key = key >= 0
        some_key = np.maximum(key, 0)
        black = (has_key & IS_BLACK_KEY[some_key]).astype(int)
        x_ranges = np.array([[press_x_range(b, t) for t in (False, True)] for b in (False, True)])
        x_box = np.where(has_key[..., None], x_ranges[black, thumb], _REST_X_RANGE[thumb])
        y = np.where(has_key, KEY_POSITIONS[some_key, 1], rest_y)
        y_slack = np.where(has_key, _KEY_Y_SLACK, _REST_Y_SLACK[thumb])
        pressed = _KEY_TOP[some_key] - np.where(
            thumb, config.thumb_press_depth, config.press_depth
        )
        hover = self._hover_z(key)
        released = pressed + config.release_lift
        rest = _BLACK_TOP + config.rest_height
        if reach:
            never = np.zeros_like(has_key)
            conditions = [has_key, never, never]
        else:
            conditions = [state == _PRESS, state == _HOVER, state == _RELEASE]
        z_low = np.select(conditions, [pressed, hover, released], rest)
        z_high = np.select(
            conditions, [pressed, hover + _HOVER_Z_SLACK, released], rest + _REST_Z_SLACK
        )
        low = np.stack([x_box[..., 0], y - y_slack, z_low], axis=-1)
        high = np.stack([x_box[..., 1], y + y_slack, z_high], axis=-1)
        return low, high

    def _anchors(self, state: np.ndarray, key: np.ndarray) -> np.ndarray:
        """Where each forearm (tx, ty) lets its fingers press their keys, per step (S, 2, 2).

        One IK solve per distinct set of finger states and keys; an idle hand already goes
        where it plays next.
        """
        anchor = np.zeros((len(state), len(HAND_SIDES), 2))
        for hand in range(len(HAND_SIDES)):
            fingers = _fingers_of(hand)
            busy = (key[:, fingers] >= 0).any(axis=1)
            cache: dict[tuple, np.ndarray] = {}
            for step in np.flatnonzero(busy):
                context = (state[step, fingers].tobytes(), key[step, fingers].tobytes())
                if context not in cache:
                    cache[context] = self._reach(hand, state[step, fingers], key[step, fingers])
                anchor[step, hand] = cache[context]
            anchor[:, hand] = _fill_idle(
                anchor[:, hand], busy, np.array([0.0, self.config.forearm_depth])
            )
        return anchor

    def _reach(self, hand: int, state: np.ndarray, key: np.ndarray) -> np.ndarray:
        """The forearm (tx, ty) from which the hand presses all its fingers' keys best."""
        fingers = _fingers_of(hand)
        resting_y = self._resting_y[fingers]
        with_key = key >= 0
        initial = self._nominal[hand].copy()
        tx = np.mean(KEY_POSITIONS[key[with_key], 1] - resting_y[with_key])
        initial[self._forearm[hand][0]] = tx
        all_state = np.zeros(NUM_FINGERS, np.int8)
        all_key = np.full(NUM_FINGERS, -1)
        all_rest_y = np.zeros(NUM_FINGERS)
        all_state[fingers], all_key[fingers], all_rest_y[fingers] = state, key, resting_y + tx
        low, high = (box[fingers] for box in self._boxes(all_state, all_key, all_rest_y, True))
        weights = np.where(with_key, np.sqrt(_ANCHOR_WEIGHT[state]), 1.0)
        floor = self._knuckle_floor(np.where(with_key, _PRESS, _REST), key)
        pose = initial
        for _ in range(_OFFLINE_SOLVES):
            pose = self._solve(
                hand, (low + high) / 2, (high - low) / 2, weights, floor, pose, free_forearm=True
            )
        forearm = pose[self._forearm[hand]]
        thumb_key = key[0]
        if thumb_key >= 0 and not IS_BLACK_KEY[thumb_key]:  # a finger with a key is not resting
            # The forearm's line along the keys is at y = tx; the thumb lies on one side of it.
            side = np.sign(resting_y[0])
            inset = (KEY_POSITIONS[thumb_key, 1] - forearm[0]) * side
            if inset < self.config.thumb_inset:
                forearm[0] = KEY_POSITIONS[thumb_key, 1] - side * self.config.thumb_inset
        return forearm

    def _plan(self, dynamics: list[ForearmDynamics]) -> Plan:
        """The targets and forearm commands of every step."""
        num_steps = len(self.trajectory) + 1
        state, key, touch = finger_states(self.presses, num_steps, self.config)
        anchor = self._separate_hands(self._anchors(state, key), key)
        command = np.zeros_like(anchor)
        expected = np.zeros((num_steps + 1, len(HAND_SIDES), 2))
        for hand, ik in enumerate(self.hands):
            columns = self._forearm[hand]
            command[:, hand], expected[:, hand] = dynamics[hand].plan(
                anchor[:, hand], self.config.forearm_horizon, ik.lower[columns], ik.upper[columns]
            )
        rest_y = self._resting_y + expected[1:, _HAND_OF_FINGER, 0]
        low, high = self._boxes(np.where(touch, _RELEASE, state), key, rest_y, reach=False)
        return Plan(
            state=state,
            key=key,
            touch=touch,
            targets=(low + high) / 2,
            slack=(high - low) / 2,
            weights=_TIP_WEIGHT[state],
            forearm_command=command,
            forearm_expected=expected,
        )

    def _separate_hands(self, anchor: np.ndarray, key: np.ndarray) -> np.ndarray:
        """Moves the forearms apart where their innermost fingertips would come too close.

        A fingertip with a key is over its key, one without at its resting place, widened
        inwards by its box's slack across the keyboard. An idle hand makes all the room; two
        busy hands share it, unless both innermost fingertips are on keys: no move of the
        forearms parts those.
        """
        has_key = key >= 0
        inwards = np.where(_HAND_OF_FINGER == 0, -1.0, 1.0)  # the right hand plays higher
        resting = self._resting_y + anchor[:, _HAND_OF_FINGER, 0]
        resting += inwards * _REST_Y_SLACK[_IS_THUMB.astype(int)]
        y = np.where(has_key, KEY_POSITIONS[np.maximum(key, 0), 1], resting)
        right, left = _fingers_of(0), _fingers_of(1)
        right_y, left_y = y[:, right], y[:, left]
        right_key, left_key = has_key[:, right], has_key[:, left]
        rows = np.arange(len(y))
        right_inner, left_inner = right_y.argmin(axis=1), left_y.argmax(axis=1)
        gap = right_y[rows, right_inner] - left_y[rows, left_inner]
        overlap = np.maximum(self.config.hand_clearance - gap, 0.0)
        overlap[right_key[rows, right_inner] & left_key[rows, left_inner]] = 0.0
        right_busy, left_busy = right_key.any(axis=1), left_key.any(axis=1)
        right_share = np.where(right_busy, np.where(left_busy, 0.5, 0.0), 1.0)
        anchor = anchor.copy()
        anchor[:, 0, 0] += right_share * overlap
        anchor[:, 1, 0] -= (1.0 - right_share) * overlap
        return anchor


def _fingers_of(hand: int) -> slice:
    """The trajectory's finger indices of ``hand`` (0 right, 1 left)."""
    return slice(hand * FINGERS_PER_HAND, (hand + 1) * FINGERS_PER_HAND)


def _fill_idle(values: np.ndarray, busy: np.ndarray, default: np.ndarray) -> np.ndarray:
    """``values`` (S, ...) where ``busy``, elsewhere the next busy value.

    After the last busy step, the last; ``default`` everywhere if never busy.
    """
    if not busy.any():
        return np.broadcast_to(default, values.shape).copy()
    busy_steps = np.flatnonzero(busy)
    following = np.searchsorted(busy_steps, np.arange(len(values)))
    return values[busy_steps[np.minimum(following, len(busy_steps) - 1)]]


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


def play_episode(env, expert, seed: int | None = None) -> Episode:
    """Plays one full episode of ``env`` (a ``piano_sim.env.PianoEnv``) with ``expert``.

    The commands are applied as given (``env.step_command``), as the graph's simulator applies
    them.

    Args:
        env: the environment, built for the expert's piece (its physics read by the expert).
        expert: an ``Expert``, or anything with its ``act(step, joint_positions)``.
        seed: the reset seed.
    """
    physics = env.physics
    env.reset(seed=seed)
    keys, sustain, goal_keys, goal_sustain = [], [], [], []
    for step in range(env.num_steps):
        command = expert.act(step, physics.joint_positions)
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

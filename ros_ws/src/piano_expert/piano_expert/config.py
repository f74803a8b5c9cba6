"""The scripted expert's settings: every tuning constant of its planning and acting.

Units: lengths in m, forces in N, times in control steps, joint values in actuator units
(rad, or m for the forearm slides). Per-finger-state tuples are in the order rest, hover,
press, release (``piano_expert.planning``); per-key-colour ones white, black; per-finger-kind
ones fingers, thumb. The keyboard's geometry is not a setting: ``piano_expert.geometry``.
"""

import math
from dataclasses import dataclass, field, fields

from piano_expert.errors import ExpertError
from piano_expert.ik import IKConfig
from piano_sim.hands import HAND_JOINTS

# The actuated coordinates a seed posture may name: the joints, and the tendons J0 (J1 + J2)
# of the four fingers.
_SEED_COORDINATES = frozenset(HAND_JOINTS) | {f"{finger}J0" for finger in ("FF", "MF", "RF", "LF")}


@dataclass(frozen=True)
class ExpertConfig:
    """Settings of the scripted expert (lengths in m, forces in N, times in control steps)."""

    # --- Presses: how deep, how hard, when (see piano_expert.planning.finger_presses).
    press_depth: float = 0.006
    """Depth (m) of a pressing finger's site below its key's top: the pressed key's surface."""
    thumb_press_depth: float = -0.004
    """The same for the thumb (m), which touches the key with the pad below its site."""
    push_depth: float = 0.04
    """Depth (m) a pressing fingertip is aimed deeper still once placed, so its servos push."""
    finger_force: float = 1.0
    """Downward force (N) a finger's own servos add while it presses its key."""
    thumb_force: float = 3.0
    """The same for the thumb (N), whose reach ends close to the keys."""
    approach_frames: int = 3
    """Steps before its press that a fingertip hovers over its key."""
    touch_lead: int = 1
    """Steps before the onset that a finger is brought down onto its key."""
    thumb_touch_lead: int = 2
    """The same for the thumb (steps)."""
    press_lead: int = 0
    """Steps before the onset that a finger starts pushing its key down (its servos lag)."""
    thumb_press_lead: int = 1
    """The same for the thumb (steps)."""
    release_lead: int = 0
    """Steps before the offset that the lift is commanded."""

    # --- Heights of the fingertips over the keys.
    hover_height: float = 0.012
    """Height (m) of an approaching fingertip over the black-key tops (its middle phalanx)."""
    thumb_hover_height: float = 0.012
    """Height (m) of the approaching thumb's pad above its white key's top."""
    rest_height: float = 0.015
    """Height (m) of an idle fingertip above the black-key tops."""
    release_lift: float = 0.01
    """Height (m) above its pressed place where a fingertip only touches its key."""

    # --- Where along a key fingertips press (see piano_expert.planning.press_x_range).
    black_press_length: float = 0.045
    """Length (m) of a black key's front part, up to its front edge, that fingertips press."""
    black_edge_margin: float = 0.005
    """Distance (m) a fingertip site keeps from a black key's front edge."""
    white_press_margin: float = 0.01
    """Distance (m) in front of the black keys' front edge from which white keys are pressed."""
    thumb_edge_margin: float = 0.015
    """Distance (m) the thumb's site keeps from the white keys' front edge."""
    finger_share: float = 0.7
    """Fraction (0..1) of the white keys' press length, from the back, the fingers use."""

    # --- Fingertip target boxes. A fingertip over a key keeps to its middle across the
    # keyboard; a resting one anywhere near its place in the hand, the thumb in front, out of
    # the fingers' way.
    key_y_slack: float = 0.001
    """Half-width (m) across the keyboard of a fingertip's box over its key."""
    rest_y_slack: tuple[float, float] = (0.03, 0.015)
    """Half-widths (m) across the keyboard of a resting fingertip's box (fingers, thumb)."""
    rest_x_range: tuple[tuple[float, float], tuple[float, float]] = ((-0.04, 0.07), (0.045, 0.07))
    """Range (m) of x, along the keys, of a resting fingertip's box (fingers, thumb)."""
    hover_z_slack: float = 0.006
    """Height (m) of a hovering fingertip's box, up from its hover height."""
    rest_z_slack: float = 0.03
    """Height (m) of a resting fingertip's box, up from its rest height."""
    # The last finger joints (not the thumb's, which lies flat) keep above the keys below
    # them: a curled finger's knuckle would press them otherwise.
    knuckle_clearance: float = 0.008
    """Least height (m) of a finger's last joint above the key tops below it."""
    knuckle_room: float = 1.0
    """Height (m) of a last joint's box, up from that least height: in effect unbounded."""
    knuckle_weight: float = 1.0
    """IK weight of a last joint's height (a fingertip's weight is about 1)."""

    # --- The guards of the acting step. A pressing fingertip goes down only this close to
    # its key's middle across the keyboard and to its box along it; once near the key's top
    # it keeps pressing this far from the middle. A white key is pressed as far off its middle
    # as it is held: the fingers, the thumb most, stray across the keys by several mm and
    # would wait above their key for steps otherwise.
    descend_tolerance: tuple[float, float] = (0.009, 0.003)
    """Most distance (m) across the keyboard from its key's middle to descend (white, black)."""
    stay_tolerance: tuple[float, float] = (0.009, 0.005)
    """Most distance (m) across the keyboard from its key's middle to keep down (white, black)."""
    along_tolerance: float = 0.01
    """Most distance (m) along the keys outside its box from which a fingertip descends."""
    down_height: float = 0.008
    """Height (m) above its key's top below which a fingertip counts as down on the key."""
    move_tolerance: float = 0.009
    """Distance (m) across the keyboard beyond its box from which a fingertip is moving."""
    lift_clearance: float = 0.005
    """Height (m) above the black-key tops below which a moving fingertip lifts first."""
    max_aim_correction: float = 0.01
    """Largest correction (m) per axis of a fingertip's aim by its measured miss."""
    push_axis_weights: tuple[float, float, float] = (3.0, 3.0, 1.0)
    """IK weights (x, y, z) of a pushing fingertip: pushing deeper must not slide off the key."""
    touch_overshoot: float = 0.6
    """Fraction of a touching fingertip's height above its target that it is aimed lower."""
    servo_overshoot: float = 1.3
    """Multiple of their way to the IK's solution the hand joints (not thumb, forearm) get."""
    thumb_descent: float = 0.008
    """Most (m) the pressing thumb is lowered per step before it reaches its key."""
    aim_feedback: float = 1.0
    """Fraction of a fingertip's measured miss (across and along the keys) added to its aim."""

    # --- The IK's preferred posture: the seed, a hovering hand, with its fingertips placed.
    seed_posture: tuple[tuple[str, float], ...] = (
        ("WRJ1", 0.3),
        ("FFJ3", 0.45),
        ("FFJ0", 0.9),
        ("MFJ3", 0.45),
        ("MFJ0", 0.9),
        ("RFJ3", 0.45),
        ("RFJ0", 0.9),
        ("LFJ3", 0.45),
        ("LFJ0", 0.9),
        ("THJ5", 0.6),
        ("THJ4", 0.5),
        ("THJ1", 0.4),
    )
    """(joint, value) of the seed in actuator units (rad; J0 is the J1 + J2 tendon), others 0."""
    nominal_slack: tuple[float, float, float] = (0.02, 0.003, 0.005)
    """Half-sizes (m, x y z) of the fingertip boxes that shape the preferred posture."""
    posture_weight: float = 0.001
    """IK weight of each actuator coordinate's distance to the preferred posture."""
    wrist_yaw_posture_weight: float = 0.05
    """The same for the wrist's yaw (WRJ2), which would turn the hand otherwise."""
    forearm_depth_posture_weight: float = 1.0
    """The same for forearm_ty, which keeps the hand at ``forearm_depth``."""
    offline_solves: int = 5
    """IK solves run back to back where the plan needs a converged pose."""
    anchor_weights: tuple[float, float, float, float] = (0.0, 1.0, 2.0, 2.0)
    """How much a finger's key pulls its forearm's place, per finger state."""
    tip_weights: tuple[float, float, float, float] = (1.0, 0.3, 1.0, 1.0)
    """IK weight of a fingertip per finger state."""

    # --- The forearms (see piano_expert.forearm).
    forearm_depth: float = 0.03
    """forearm_ty (m) the hands prefer: near 0 the thumb reaches only the keys' front edge."""
    forearm_horizon: int = 2
    """Steps ahead the forearm plan looks at where its hand must be."""
    forearm_regulariser: float = 0.1
    """Weight of a forearm command's own distance to the reference, against the tracking."""
    forearm_feedback: float = 1.0
    """Gain on the forearm's measured lag (m) behind its plan, added to its command."""
    thumb_inset: float = 0.09
    """Least distance (m) across the keyboard from a forearm's line to its thumb's white key."""
    hand_clearance: float = 0.03
    """Least gap (m) across the keyboard between the two hands' innermost fingertips."""
    ik: IKConfig = field(default_factory=IKConfig)
    """The IK solver's settings."""

    def __post_init__(self):
        """Checks the values.

        Raises:
            ExpertError: naming the first field of a nonsense value.
        """
        for item in fields(self):
            value = getattr(self, item.name)
            if item.type is int and (isinstance(value, bool) or not isinstance(value, int)):
                raise ExpertError(f"{item.name} must be a whole number, got {value!r}")
            if item.type in (int, float) and not math.isfinite(value):
                raise ExpertError(f"{item.name} must be finite, got {value!r}")
        at_least_zero = (
            "approach_frames", "touch_lead", "thumb_touch_lead", "press_lead",
            "thumb_press_lead", "release_lead", "forearm_horizon", "push_depth",
            "finger_force", "thumb_force", "thumb_descent", "touch_overshoot",
            "servo_overshoot", "hover_height", "thumb_hover_height", "rest_height",
            "release_lift", "black_edge_margin", "white_press_margin", "thumb_edge_margin",
            "key_y_slack", "hover_z_slack", "rest_z_slack", "knuckle_clearance",
            "knuckle_weight", "along_tolerance", "move_tolerance", "down_height", "lift_clearance",
            "max_aim_correction", "aim_feedback", "posture_weight", "wrist_yaw_posture_weight",
            "forearm_depth_posture_weight", "forearm_regulariser", "forearm_feedback",
            "thumb_inset", "hand_clearance",
        )  # fmt: skip
        for name in at_least_zero:
            _check(getattr(self, name) >= 0, name, "must be >= 0", getattr(self, name))
        for name in ("black_press_length", "knuckle_room", "offline_solves"):
            _check(getattr(self, name) > 0, name, "must be > 0", getattr(self, name))
        _check(0 <= self.finger_share <= 1, "finger_share", "must be in [0, 1]", self.finger_share)
        sizes = {
            "rest_y_slack": 2, "descend_tolerance": 2, "stay_tolerance": 2,
            "push_axis_weights": 3, "nominal_slack": 3, "anchor_weights": 4, "tip_weights": 4,
        }  # fmt: skip
        for name, size in sizes.items():
            values = getattr(self, name)
            ok = len(values) == size and all(math.isfinite(v) and v >= 0 for v in values)
            _check(ok, name, f"must be {size} finite values >= 0", values)
        ranges = self.rest_x_range
        ok = len(ranges) == 2 and all(
            len(r) == 2 and all(map(math.isfinite, r)) and r[0] <= r[1] for r in ranges
        )
        _check(ok, "rest_x_range", "must be two finite (low, high) pairs, low <= high", ranges)
        names = [name for name, _ in self.seed_posture]
        unknown = sorted(set(names) - _SEED_COORDINATES)
        _check(not unknown, "seed_posture", "names unknown joints", unknown)
        _check(len(set(names)) == len(names), "seed_posture", "names a joint twice", names)
        values = [value for _, value in self.seed_posture]
        _check(all(map(math.isfinite, values)), "seed_posture", "must be finite", values)
        _check(isinstance(self.ik, IKConfig), "ik", "must be an IKConfig", self.ik)


def _check(ok: bool, name: str, problem: str, value) -> None:
    if not ok:
        raise ExpertError(f"{name} {problem}, got {value!r}")

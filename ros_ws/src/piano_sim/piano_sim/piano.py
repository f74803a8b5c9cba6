"""The 88-key piano: RoboPianist's key geometry, hinge joints and activation threshold.

Frame: +x points toward the player (key fronts at x = +0.075), y runs along the keyboard from
low to high, z is up. Key k is MIDI pitch 21 + k (key 0 = A0, key 39 = C4, key 87 = C8).
"""

import math
from typing import TYPE_CHECKING

import numpy as np

from piano_score.trajectory import NUM_KEYS
from piano_sim._mjcf import mjcf_module

if TYPE_CHECKING:
    from dm_control import mjcf

WHITE_KEY_LENGTH = 0.15
WHITE_KEY_WIDTH = 0.0225
WHITE_KEY_HEIGHT = 0.0225
WHITE_KEY_MASS = 0.04
WHITE_KEY_TRAVEL = 0.01
BLACK_KEY_LENGTH = 0.09
BLACK_KEY_WIDTH = 0.01
BLACK_KEY_HEIGHT = 0.018
BLACK_KEY_MASS = 0.02
BLACK_KEY_TRAVEL = 0.008
# Black-key tops stand this far above the white-key tops.
BLACK_KEY_RISE = 0.0125
KEY_SPACING = 0.001
NUM_WHITE_KEYS = 52
PIANO_LENGTH = NUM_WHITE_KEYS * WHITE_KEY_WIDTH + (NUM_WHITE_KEYS - 1) * KEY_SPACING
WHITE_KEY_PITCH = WHITE_KEY_WIDTH + KEY_SPACING

WHITE_KEY_MAX_ANGLE = math.atan(WHITE_KEY_TRAVEL / WHITE_KEY_LENGTH)
BLACK_KEY_MAX_ANGLE = math.atan(BLACK_KEY_TRAVEL / BLACK_KEY_LENGTH)
# A key counts as pressed within this angle of full travel: RoboPianist's literal 0.5 degrees
# (3.7e-9 rad above math.radians(0.5)).
ACTIVATION_THRESHOLD = 0.00872665

KEY_STIFFNESS = 2.0
KEY_SPRINGREF = math.radians(-1.0)
KEY_DAMPING = 0.05
KEY_ARMATURE = 0.001

WHITE_KEY_RGBA = (0.9, 0.9, 0.9, 1.0)
BLACK_KEY_RGBA = (0.1, 0.1, 0.1, 1.0)
BASE_RGBA = (0.15, 0.15, 0.15, 1.0)
BASE_HALF_SIZE = (0.05, PIANO_LENGTH / 2, 0.02)
BASE_POS = (-WHITE_KEY_LENGTH / 2 - BASE_HALF_SIZE[0] - 0.002, 0.0, BASE_HALF_SIZE[2])

# Pitch classes, counted from A (key 0), that are black keys.
_BLACK_PITCH_CLASSES = (1, 4, 6, 9, 11)

IS_BLACK_KEY = np.array([k % 12 in _BLACK_PITCH_CLASSES for k in range(NUM_KEYS)])
WHITE_KEYS = np.flatnonzero(~IS_BLACK_KEY)
BLACK_KEYS = np.flatnonzero(IS_BLACK_KEY)
KEY_MAX_ANGLE = np.where(IS_BLACK_KEY, BLACK_KEY_MAX_ANGLE, WHITE_KEY_MAX_ANGLE)
KEY_HALF_SIZE = np.where(
    IS_BLACK_KEY[:, None],
    np.array([BLACK_KEY_LENGTH, BLACK_KEY_WIDTH, BLACK_KEY_HEIGHT]) / 2,
    np.array([WHITE_KEY_LENGTH, WHITE_KEY_WIDTH, WHITE_KEY_HEIGHT]) / 2,
)


def _black_key_y(white_left: int) -> float:
    """y of a black key whose left neighbour is white key ``white_left`` (of 0..51).

    The sum is formed in RoboPianist's order (its group's first white key, then the key's place
    in its group of two or three), so that positions agree to the last bit; a black key at
    ``(white_left + 1) * pitch`` is up to 1e-16 m away.
    """
    group_start = white_left
    while group_start > 0 and (group_start - 2) % 7 not in (
        0,
        3,
    ):  # twins at 2 + 7n, triplets 5 + 7n
        group_start -= 1
    place = white_left - group_start
    return -PIANO_LENGTH * 0.5 + (place + 1) * WHITE_KEY_PITCH + group_start * WHITE_KEY_PITCH


def _key_positions() -> np.ndarray:
    """(88, 3) key body positions (the centre of each key's box at rest)."""
    positions = np.zeros((NUM_KEYS, 3))
    white_index = np.cumsum(~IS_BLACK_KEY) - 1  # of each key, or of the white key left of it
    for key in range(NUM_KEYS):
        if IS_BLACK_KEY[key]:
            positions[key, 1] = _black_key_y(int(white_index[key]))
        else:
            positions[key, 1] = (
                -PIANO_LENGTH * 0.5 + WHITE_KEY_WIDTH * 0.5 + white_index[key] * WHITE_KEY_PITCH
            )
    # RoboPianist places the lone low black key (A#0) by its own rule.
    positions[1, 1] = WHITE_KEY_WIDTH + 0.5 * (-PIANO_LENGTH + KEY_SPACING)
    black_x = -WHITE_KEY_LENGTH / 2 + BLACK_KEY_LENGTH / 2
    positions[:, 0] = np.where(IS_BLACK_KEY, black_x, 0.0)
    positions[:, 2] = np.where(
        IS_BLACK_KEY,
        WHITE_KEY_HEIGHT + BLACK_KEY_RISE - BLACK_KEY_HEIGHT / 2,
        WHITE_KEY_HEIGHT / 2,
    )
    return positions


KEY_POSITIONS = _key_positions()


def key_body_name(key: int) -> str:
    """MJCF name of key ``key``'s body: ``white_key_<k>`` or ``black_key_<k>``."""
    return f"{'black' if IS_BLACK_KEY[key] else 'white'}_key_{key}"


def key_joint_name(key: int) -> str:
    """MJCF name of key ``key``'s hinge joint."""
    return key_body_name(key) + "_joint"


def key_geom_name(key: int) -> str:
    """MJCF name of key ``key``'s box geom."""
    return key_body_name(key) + "_geom"


def build_piano(contact_solref_timeconst: float) -> "mjcf.RootElement":
    """Builds the piano MJCF model (name ``piano``), keys in key order.

    Args:
        contact_solref_timeconst: solref time constant of the piano's contacts; RoboPianist
            uses twice the physics timestep.
    """
    root = mjcf_module().RootElement(model="piano")
    root.compiler.angle = "radian"
    root.compiler.autolimits = True
    # Keys collide only with the hands, never with each other or the base.
    root.default.geom.set_attributes(
        type="box", contype=0, conaffinity=1, solref=(contact_solref_timeconst, 1)
    )
    root.default.joint.set_attributes(
        type="hinge",
        axis=(0, 1, 0),
        stiffness=KEY_STIFFNESS,
        springref=KEY_SPRINGREF,
        damping=KEY_DAMPING,
        armature=KEY_ARMATURE,
    )
    # The base is a static body (welded to the world), as RoboPianist's: a geom straight in the
    # worldbody compiles to another body and geom order, and the hands' contacts then step
    # differently in their last bits.
    base = root.worldbody.add("body", name="base", pos=BASE_POS)
    base.add("geom", name="base", size=BASE_HALF_SIZE, rgba=BASE_RGBA)
    for key in range(NUM_KEYS):
        black = bool(IS_BLACK_KEY[key])
        half_size = KEY_HALF_SIZE[key]
        body = root.worldbody.add("body", name=key_body_name(key), pos=KEY_POSITIONS[key])
        body.add(
            "geom",
            name=key_geom_name(key),
            size=half_size,
            mass=BLACK_KEY_MASS if black else WHITE_KEY_MASS,
            rgba=BLACK_KEY_RGBA if black else WHITE_KEY_RGBA,
        )
        body.add(
            "joint",
            name=key_joint_name(key),
            pos=(-half_size[0], 0, 0),
            range=(0.0, KEY_MAX_ANGLE[key]),
        )
    return root

"""Where the keys are and how the fingers are numbered: the fixed facts the expert plans on.

Lengths in m, in the piano's frame (x grows towards the player, y along the keyboard, z up).
"""

import numpy as np

from piano_score.trajectory import NUM_FINGERS
from piano_sim.hands import FINGERTIP_BODIES
from piano_sim.piano import IS_BLACK_KEY, KEY_HALF_SIZE, KEY_POSITIONS

FINGERS_PER_HAND = len(FINGERTIP_BODIES)
IS_THUMB = np.arange(NUM_FINGERS) % FINGERS_PER_HAND == 0
HAND_OF_FINGER = np.arange(NUM_FINGERS) // FINGERS_PER_HAND

KEY_TOP = KEY_POSITIONS[:, 2] + KEY_HALF_SIZE[:, 2]
BLACK_TOP = KEY_TOP[IS_BLACK_KEY].max()
WHITE_TOP = KEY_TOP[~IS_BLACK_KEY].max()
BLACK_KEY_FRONT = (KEY_POSITIONS[IS_BLACK_KEY, 0] + KEY_HALF_SIZE[IS_BLACK_KEY, 0]).max()
WHITE_KEY_FRONT = (KEY_POSITIONS[:, 0] + KEY_HALF_SIZE[:, 0]).max()
# The thumb touches a key with its pad, which lies this far below its fingertip site.
THUMB_PAD = 0.008


def fingers_of(hand: int) -> slice:
    """The trajectory's finger indices of ``hand`` (0 right, 1 left)."""
    return slice(hand * FINGERS_PER_HAND, (hand + 1) * FINGERS_PER_HAND)

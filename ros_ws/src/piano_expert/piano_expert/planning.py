"""The expert's plan of a piece, made once before it is played.

Each note of the trajectory's fingering becomes a press of its finger; a note without a finger
is skipped and reported (``SkippedNote``), the rest of the piece still planned. Between presses
a finger rests lifted with its hand, hovers over its next key for a few frames before the
press, or, between repeated notes, just lets the key up. For every step the IK (forearm free,
``reach``) finds where each forearm must be for its fingers' keys, the hands are moved apart
where they would collide, and the forearm commands are planned on a model of the slides' slow
servos so that the hands arrive in time.

Times: the command of step t is scored against frame t of the trajectory; a note of frames
[onset, offset) is touched from step onset - touch_lead, pushed down from onset - press_lead
and let up at offset - release_lead; a key and a finger always get at least one released step
between presses.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from piano_expert.config import ExpertConfig
from piano_expert.errors import ExpertError
from piano_expert.forearm import ForearmDynamics
from piano_expert.geometry import (
    BLACK_KEY_FRONT,
    BLACK_TOP,
    HAND_OF_FINGER,
    IS_THUMB,
    KEY_TOP,
    THUMB_PAD,
    WHITE_KEY_FRONT,
    WHITE_TOP,
    fingers_of,
)
from piano_score.notes import pitch_name
from piano_score.trajectory import LOWEST_MIDI_PITCH, NUM_FINGERS, NUM_KEYS, NoteTrajectory
from piano_sim.hands import HAND_SIDES
from piano_sim.piano import IS_BLACK_KEY, KEY_POSITIONS

# Finger states of the plan.
REST, HOVER, PRESS, RELEASE = range(4)

NO_FINGER = "no finger"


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


@dataclass(frozen=True)
class SkippedNote:
    """A note of the trajectory the expert does not play: ``key`` down in frames [onset,
    offset), and why."""

    key: int
    onset: int
    offset: int
    reason: str

    def __str__(self) -> str:
        """E.g. "key 36 (A3) frames 1140-1151"."""
        name = pitch_name(self.key + LOWEST_MIDI_PITCH)
        return f"key {self.key} ({name}) frames {self.onset}-{self.offset - 1}"


def describe_skipped(skipped: Sequence[SkippedNote], shown: int = 10) -> str:
    """One line: how many notes were skipped, why, and the first ``shown`` of them.

    E.g. "2 notes skipped (no finger): key 36 (A3) frames 1140-1151, key 40 (C#4) frames 9-12".
    """
    if not skipped:
        return "no note skipped"
    reasons = ", ".join(sorted({note.reason for note in skipped}))
    listed = ", ".join(str(note) for note in skipped[:shown])
    more = f" and {len(skipped) - shown} more" if len(skipped) > shown else ""
    plural = "note" if len(skipped) == 1 else "notes"
    return f"{len(skipped)} {plural} skipped ({reasons}): {listed}{more}"


def finger_presses(
    trajectory: NoteTrajectory, config: ExpertConfig
) -> tuple[list[list[Press]], list[SkippedNote]]:
    """Each finger's presses (fingers 0..9) in time order, from the trajectory's fingering,
    and the notes it skips.

    A note is a run of frames in which its key is down with one finger; a run without a finger
    is skipped. A press starts ``touch_lead`` steps before the onset, the fingertip only
    touching the key until ``press_lead`` steps before it (the thumb's leads for the thumb),
    and ends ``release_lead`` steps early; it starts later or ends earlier where needed so
    that a key and a finger are released for at least one step between presses. Where one
    finger plays two keys at once, the later note wins.

    Raises:
        ExpertError: the trajectory has no fingering at all.
    """
    fingers = trajectory.key_fingers
    if fingers is None:
        raise ExpertError(f"trajectory {trajectory.name!r} has no fingering")
    notes = []  # (onset, offset, key, finger)
    skipped = []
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
            onset, offset = int(frames[first]), int(frames[last]) + 1
            finger = int(fingers[frames[first], key])
            if finger < 0:
                skipped.append(SkippedNote(key, onset, offset, NO_FINGER))
            else:
                notes.append((onset, offset, key, finger))
    notes.sort()
    skipped.sort(key=lambda note: (note.onset, note.key))
    by_finger: list[list[list[int]]] = [[] for _ in range(NUM_FINGERS)]  # [key, start, push, end]
    last_of_key: dict[int, list[int]] = {}
    for onset, offset, key, finger in notes:
        thumb = IS_THUMB[finger]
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
    return [[Press(*press) for press in finger] for finger in by_finger], skipped


def press_x_range(black: bool, thumb: bool, config: ExpertConfig) -> tuple[float, float]:
    """The x interval in which a fingertip site presses a key (x grows towards the player).

    Black keys are pressed along their front part, where the spring needs less force. White
    keys are pressed in front of the black keys, clear of them: the fingers on the back part
    of that space, the thumb on the front part, where it reaches down and passes under the
    fingers; its pad lies behind its site, so it keeps further from the key's front edge.
    """
    if black:
        return (
            BLACK_KEY_FRONT - config.black_press_length,
            BLACK_KEY_FRONT - config.black_edge_margin,
        )
    back = BLACK_KEY_FRONT + config.white_press_margin
    front = WHITE_KEY_FRONT - config.thumb_edge_margin
    split = back + config.finger_share * (front - back)
    return (split, front) if thumb else (back, split)


def finger_states(
    presses: list[list[Press]], num_steps: int, config: ExpertConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(num_steps, 10) state, key and touch of every finger from its presses (see ``Plan``)."""
    state = np.full((num_steps, NUM_FINGERS), REST, np.int8)
    key = np.full((num_steps, NUM_FINGERS), -1, np.int16)
    touch = np.zeros((num_steps, NUM_FINGERS), bool)
    for finger, finger_presses_ in enumerate(presses):
        free_from, previous_key = 0, -1
        for press in finger_presses_:
            if press.start >= num_steps:
                break
            hover = max(free_from, press.start - config.approach_frames)
            repeated = press.key == previous_key and hover == free_from
            state[hover : press.start, finger] = RELEASE if repeated else HOVER
            state[press.start : press.end, finger] = PRESS
            touch[press.start : press.push, finger] = True
            key[hover : press.end, finger] = press.key
            free_from, previous_key = press.end, press.key
    return state, key, touch


def hover_z(key: np.ndarray, config: ExpertConfig) -> np.ndarray:
    """(..., 10) height of a fingertip hovering over ``key`` (..., 10)."""
    some_key = np.maximum(key, 0)
    return np.where(
        IS_THUMB & ~IS_BLACK_KEY[some_key],
        KEY_TOP[some_key] + THUMB_PAD + config.thumb_hover_height,
        BLACK_TOP + config.hover_height,
    )


def knuckle_floor(state: np.ndarray, key: np.ndarray, config: ExpertConfig) -> np.ndarray:
    """Height each finger's last joint keeps above (white keys if on one, else black)."""
    on_white = (state == PRESS) & ~IS_BLACK_KEY[np.maximum(key, 0)]
    return np.where(on_white, WHITE_TOP, BLACK_TOP) + config.knuckle_clearance


def target_boxes(
    state: np.ndarray, key: np.ndarray, rest_y: np.ndarray, reach: bool, config: ExpertConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (..., 10, 3) of the fingertip target boxes.

    Args:
        state: (..., 10) the fingers' states.
        key: (..., 10) their keys.
        rest_y: (..., 10) where resting fingertips go along the keyboard.
        reach: every finger with a key is placed pressing it (to find where the forearm
            must be), not as its state says.
        config: the expert's settings.
    """
    thumb = np.broadcast_to(IS_THUMB, state.shape).astype(int)
    has_key = key >= 0
    some_key = np.maximum(key, 0)
    black = (has_key & IS_BLACK_KEY[some_key]).astype(int)
    x_ranges = np.array(
        [[press_x_range(b, t, config) for t in (False, True)] for b in (False, True)]
    )
    x_box = np.where(
        has_key[..., None], x_ranges[black, thumb], np.array(config.rest_x_range)[thumb]
    )
    y = np.where(has_key, KEY_POSITIONS[some_key, 1], rest_y)
    y_slack = np.where(has_key, config.key_y_slack, np.array(config.rest_y_slack)[thumb])
    pressed = KEY_TOP[some_key] - np.where(thumb, config.thumb_press_depth, config.press_depth)
    hover = hover_z(key, config)
    released = pressed + config.release_lift
    rest = BLACK_TOP + config.rest_height
    if reach:
        never = np.zeros_like(has_key)
        conditions = [has_key, never, never]
    else:
        conditions = [state == PRESS, state == HOVER, state == RELEASE]
    z_low = np.select(conditions, [pressed, hover, released], rest)
    z_high = np.select(
        conditions, [pressed, hover + config.hover_z_slack, released], rest + config.rest_z_slack
    )
    low = np.stack([x_box[..., 0], y - y_slack, z_low], axis=-1)
    high = np.stack([x_box[..., 1], y + y_slack, z_high], axis=-1)
    return low, high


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


# Where a hand's forearm (tx, ty) lets its fingers press their keys, from (hand, the five
# fingers' states, their keys): an IK solve with the forearm free (``IKActor.reach``).
Reach = Callable[[int, np.ndarray, np.ndarray], np.ndarray]


def plan_piece(
    presses: list[list[Press]],
    num_steps: int,
    config: ExpertConfig,
    reach: Reach,
    resting_y: np.ndarray,
    dynamics: Sequence[ForearmDynamics],
    forearm_limits: Sequence[tuple[np.ndarray, np.ndarray]],
) -> Plan:
    """The targets and forearm commands of every step.

    Args:
        presses: each finger's presses (``finger_presses``).
        num_steps: the steps planned, the trajectory's frames and one after.
        config: the expert's settings.
        reach: the forearm place of a hand's fingers and keys.
        resting_y: (10,) where each resting fingertip is across the keyboard, the forearm
            at tx = 0.
        dynamics: each hand's forearm slides (right, left).
        forearm_limits: each hand's lowest and highest forearm (tx, ty) commands.
    """
    state, key, touch = finger_states(presses, num_steps, config)
    anchor = separate_hands(forearm_anchors(state, key, reach, config), key, resting_y, config)
    command = np.zeros_like(anchor)
    expected = np.zeros((num_steps + 1, len(HAND_SIDES), 2))
    for hand, (lower, upper) in enumerate(forearm_limits):
        command[:, hand], expected[:, hand] = dynamics[hand].plan(
            anchor[:, hand], config.forearm_horizon, lower, upper, config.forearm_regulariser
        )
    rest_y = resting_y + expected[1:, HAND_OF_FINGER, 0]
    low, high = target_boxes(np.where(touch, RELEASE, state), key, rest_y, False, config)
    return Plan(
        state=state,
        key=key,
        touch=touch,
        targets=(low + high) / 2,
        slack=(high - low) / 2,
        weights=np.array(config.tip_weights)[state],
        forearm_command=command,
        forearm_expected=expected,
    )


def shift_forearms(plan: Plan, offsets: np.ndarray, dynamics: Sequence[ForearmDynamics]) -> Plan:
    """``plan`` with ``offsets`` (T + 1, 2), in m, added to the two hands' forearm_tx commands
    and the forearms predicted under them; the fingertip targets stay.

    Raises:
        ExpertError: the offsets are not one (right, left) pair per step of the plan.
    """
    offsets = np.asarray(offsets, dtype=np.float64)
    if offsets.shape != plan.forearm_command.shape[:2]:
        raise ExpertError(
            f"expected forearm offsets of shape {plan.forearm_command.shape[:2]}, "
            f"got {offsets.shape}"
        )
    command = plan.forearm_command.copy()
    command[:, :, 0] += offsets
    expected = np.stack(
        [slides.rollout(command[:, hand]) for hand, slides in enumerate(dynamics)], axis=1
    )
    return replace(plan, forearm_command=command, forearm_expected=expected)


def forearm_anchors(
    state: np.ndarray, key: np.ndarray, reach: Reach, config: ExpertConfig
) -> np.ndarray:
    """Where each forearm (tx, ty) lets its fingers press their keys, per step (S, 2, 2).

    One IK solve per distinct set of finger states and keys; an idle hand already goes where
    it plays next.
    """
    anchor = np.zeros((len(state), len(HAND_SIDES), 2))
    for hand in range(len(HAND_SIDES)):
        fingers = fingers_of(hand)
        busy = (key[:, fingers] >= 0).any(axis=1)
        cache: dict[tuple, np.ndarray] = {}
        for step in np.flatnonzero(busy):
            context = (state[step, fingers].tobytes(), key[step, fingers].tobytes())
            if context not in cache:
                cache[context] = reach(hand, state[step, fingers], key[step, fingers])
            anchor[step, hand] = cache[context]
        anchor[:, hand] = _fill_idle(anchor[:, hand], busy, np.array([0.0, config.forearm_depth]))
    return anchor


def separate_hands(
    anchor: np.ndarray, key: np.ndarray, resting_y: np.ndarray, config: ExpertConfig
) -> np.ndarray:
    """Moves the forearms apart where their innermost fingertips would come too close.

    A fingertip with a key is over its key, one without at its resting place, widened
    inwards by its box's slack across the keyboard. An idle hand makes all the room; two
    busy hands share it, unless both innermost fingertips are on keys: no move of the
    forearms parts those.
    """
    has_key = key >= 0
    inwards = np.where(HAND_OF_FINGER == 0, -1.0, 1.0)  # the right hand plays higher
    resting = resting_y + anchor[:, HAND_OF_FINGER, 0]
    resting += inwards * np.array(config.rest_y_slack)[IS_THUMB.astype(int)]
    y = np.where(has_key, KEY_POSITIONS[np.maximum(key, 0), 1], resting)
    right, left = fingers_of(0), fingers_of(1)
    right_y, left_y = y[:, right], y[:, left]
    right_key, left_key = has_key[:, right], has_key[:, left]
    rows = np.arange(len(y))
    right_inner, left_inner = right_y.argmin(axis=1), left_y.argmax(axis=1)
    gap = right_y[rows, right_inner] - left_y[rows, left_inner]
    overlap = np.maximum(config.hand_clearance - gap, 0.0)
    overlap[right_key[rows, right_inner] & left_key[rows, left_inner]] = 0.0
    right_busy, left_busy = right_key.any(axis=1), left_key.any(axis=1)
    right_share = np.where(right_busy, np.where(left_busy, 0.5, 0.0), 1.0)
    anchor = anchor.copy()
    anchor[:, 0, 0] += right_share * overlap
    anchor[:, 1, 0] -= (1.0 - right_share) * overlap
    return anchor


def _fill_idle(values: np.ndarray, busy: np.ndarray, default: np.ndarray) -> np.ndarray:
    """``values`` (S, ...) where ``busy``, elsewhere the next busy value.

    After the last busy step, the last; ``default`` everywhere if never busy.
    """
    if not busy.any():
        return np.broadcast_to(default, values.shape).copy()
    busy_steps = np.flatnonzero(busy)
    following = np.searchsorted(busy_steps, np.arange(len(values)))
    return values[busy_steps[np.minimum(following, len(busy_steps) - 1)]]

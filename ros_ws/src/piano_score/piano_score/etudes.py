"""Generated etudes: short seeded exercises for one or both hands, training pieces for a policy.

Kinds (`ETUDE_KINDS`):
    scale         a major or minor scale (natural, harmonic or melodic), one or two octaves up
                  and down;
    arpeggio      the notes of a major or minor triad over one or two octaves, up and down;
    broken_chord  a progression (I-IV-V-I, I-vi-IV-V, ...) played as broken-chord figures
                  (Alberti, up-down, rolled), the other hand holding the bass or the chords;
    melody        a random walk on a scale (steps, thirds, some leaps up to a sixth) in
                  quarter-ish rhythms, over a bass of whole-bar roots in the other hand;
    chords        random diatonic triads (in inversions) as block chords, with octave or
                  single bass notes in the other hand.

Every etude draws, from its own seed: the key, the mode, which hands play (the right, the left,
or both), where on the keyboard each hand plays (a register inside its range, `HAND_RANGES`,
the left hand always below the right with a gap), and the tempo (seconds per note, inside
`SECONDS_PER_NOTE`). Pieces last `MIN_SECONDS` to `MAX_SECONDS`. Notes carry their hand and no
finger, so the fingering planner fingers them as it does any MIDI file (`Score.trajectory()`).
The same kind and seed give the same etude, note for note.
"""

from collections.abc import Sequence

import numpy as np

from piano_score.notes import LEFT, RIGHT, Note, ScoreError
from piano_score.score import Score

ETUDE_KINDS = ("scale", "arpeggio", "broken_chord", "melody", "chords")
HAND_RANGES = {LEFT: (28, 67), RIGHT: (53, 100)}  # MIDI pitches: E1..G4 and F3..E7
MIN_GAP = 3  # semitones between the left hand's highest note and the right hand's lowest
SECONDS_PER_NOTE = {  # the shortest note of each kind, drawn uniformly in this range
    "scale": (0.25, 0.5),
    "arpeggio": (0.3, 0.55),
    "broken_chord": (0.3, 0.55),
    "melody": (0.3, 0.6),
    "chords": (0.6, 1.0),
}
MIN_SECONDS, MAX_SECONDS = 5.0, 15.0
VELOCITY = 80

_MODES = {
    "major": (0, 2, 4, 5, 7, 9, 11),
    "natural minor": (0, 2, 3, 5, 7, 8, 10),
    "harmonic minor": (0, 2, 3, 5, 7, 8, 11),
    "melodic minor": (0, 2, 3, 5, 7, 9, 11),  # its ascending form, both ways
}
_KEY_NAMES = ("C", "Db", "D", "Eb", "E", "F", "F#", "G", "Ab", "A", "Bb", "B")
_PROGRESSIONS = ((0, 3, 4, 0), (0, 5, 3, 4), (0, 3, 0, 4), (0, 1, 4, 0), (5, 3, 0, 4))
_BROKEN_FIGURES = {  # indices into a root-position triad plus its octave (0, 1, 2, 3)
    "alberti": (0, 2, 1, 2),
    "up": (0, 1, 2, 3),
    "up-down": (0, 1, 2, 1),
    "rolled": (0, 1, 2, 3, 2, 1),
}
_MELODY_STEPS = (-5, -3, -2, -1, 1, 2, 3, 5)  # scale degrees
_MELODY_STEP_WEIGHTS = (1, 2, 5, 10, 10, 5, 2, 1)
_HAND_CHOICES = (RIGHT, LEFT, "both")
_DECIMALS = 6


class _Writer:
    """Collects the notes of one etude, one hand's line at a time."""

    def __init__(self):
        self.notes: list[Note] = []

    def add(self, hand: str, pitches: Sequence[int], onset: float, seconds: float) -> None:
        # Rounded so that a note's end and the next note's start are the same float.
        start, end = round(onset, _DECIMALS), round(onset + seconds, _DECIMALS)
        for pitch in pitches:
            self.notes.append(Note(int(pitch), start, end, VELOCITY, hand))


class _Key:
    """A key and mode as a map from scale degrees (any integer) to MIDI pitches."""

    def __init__(self, tonic: int, mode: str):
        self.tonic, self.mode = tonic, mode
        self.steps = _MODES[mode]

    def pitch(self, degree: int) -> int:
        octave, step = divmod(degree, len(self.steps))
        return self.tonic + 12 * octave + self.steps[step]

    def triad(self, root: int) -> list[int]:
        """Root, third and fifth of the triad on scale degree `root`."""
        return [self.pitch(root + d) for d in (0, 2, 4)]

    @property
    def name(self) -> str:
        return f"{_KEY_NAMES[self.tonic % 12]} {self.mode}"


class _Plan:
    """The random draws every kind shares: hands, registers, tempo, key."""

    def __init__(self, kind: str, rng: np.random.Generator):
        self.rng = rng
        self.hands = _HAND_CHOICES[rng.integers(len(_HAND_CHOICES))]
        self.mode = list(_MODES)[rng.integers(len(_MODES))]
        self.tonic_class = int(rng.integers(12))
        low, high = SECONDS_PER_NOTE[kind]
        self.seconds = float(np.round(rng.uniform(low, high), 2))
        # the length aimed at by the kinds of free length (scales and arpeggios have their own)
        self.length = float(rng.uniform(MIN_SECONDS + self.seconds * 4, MAX_SECONDS))

    def playing(self) -> list[str]:
        return [RIGHT, LEFT] if self.hands == "both" else [self.hands]

    def tonics(self, span: int) -> dict[str, int]:
        """A tonic per playing hand such that tonic..tonic + span stays in the hand's range,
        the left hand's highest note MIN_GAP below the right hand's lowest."""
        hands = self.playing()
        candidates = {
            hand: [
                t
                for t in range(HAND_RANGES[hand][0], HAND_RANGES[hand][1] - span + 1)
                if t % 12 == self.tonic_class
            ]
            for hand in hands
        }
        for hand in hands:
            if not candidates[hand]:
                raise ScoreError(f"etude: a span of {span} semitones does not fit the {hand} hand")
        if len(hands) == 1:
            options = candidates[hands[0]]
            return {hands[0]: int(options[self.rng.integers(len(options))])}
        pairs = [
            (r, l)
            for r in candidates[RIGHT]
            for l in candidates[LEFT]  # noqa: E741
            if l + span + MIN_GAP <= r
        ]
        right, left = pairs[self.rng.integers(len(pairs))]
        return {RIGHT: int(right), LEFT: int(left)}

    def key(self, tonic: int) -> _Key:
        return _Key(tonic, self.mode)


def _fit(pitches: list[int], low: int, high: int) -> list[int]:
    """`pitches` moved by whole octaves until they lie within low..high (as far as they can)."""
    while max(pitches) > high and min(pitches) - 12 >= low:
        pitches = [p - 12 for p in pitches]
    while min(pitches) < low and max(pitches) + 12 <= high:
        pitches = [p + 12 for p in pitches]
    return pitches


def _up_and_down(plan: _Plan, writer: _Writer, octaves_degrees) -> None:
    """Each playing hand runs the degrees of one or two octaves up and down, in one key; the
    run repeats until the piece lasts MIN_SECONDS."""
    fitting = [
        octaves
        for octaves in (1, 2)
        if (2 * len(octaves_degrees(octaves)) - 1) * plan.seconds <= MAX_SECONDS
    ]
    octaves = fitting[plan.rng.integers(len(fitting))]
    up = octaves_degrees(octaves)
    run = up + up[-2::-1]
    degrees = run
    while len(degrees) * plan.seconds < MIN_SECONDS:
        degrees = degrees + run[1:]
    for hand, tonic in plan.tonics(12 * octaves).items():
        key = plan.key(tonic)
        for i, degree in enumerate(degrees):
            writer.add(hand, [key.pitch(degree)], i * plan.seconds, plan.seconds)


def _scale(plan: _Plan, writer: _Writer) -> None:
    _up_and_down(plan, writer, lambda octaves: list(range(7 * octaves + 1)))


def _arpeggio(plan: _Plan, writer: _Writer) -> None:
    _up_and_down(
        plan,
        writer,
        lambda octaves: [d + 7 * o for o in range(octaves) for d in (0, 2, 4)] + [7 * octaves],
    )


def _bars(plan: _Plan, notes_per_bar: int) -> int:
    """The most bars of `notes_per_bar` notes that fit the piece's drawn length, and enough
    for MIN_SECONDS."""
    bar = notes_per_bar * plan.seconds
    return max(int(np.ceil(MIN_SECONDS / bar)), int(plan.length // bar))


def _lead_hands(plan: _Plan, either_leads: bool) -> tuple[str, str | None]:
    """The hand with the figure, melody or chords, and the other (None when only one plays).

    With both hands the right leads, or either at random if `either_leads` (a left-hand figure
    under held chords).
    """
    hands = plan.playing()
    if len(hands) == 1:
        return hands[0], None
    if either_leads and plan.rng.random() < 0.5:
        return LEFT, RIGHT
    return RIGHT, LEFT


_SPAN = 12 + 9  # semitones each hand's window spans in the chordal kinds


def _broken_chord(plan: _Plan, writer: _Writer) -> None:
    figure = list(_BROKEN_FIGURES.values())[plan.rng.integers(len(_BROKEN_FIGURES))]
    progression = _PROGRESSIONS[plan.rng.integers(len(_PROGRESSIONS))]
    bars = _bars(plan, len(figure))
    moving, holding = _lead_hands(plan, either_leads=True)
    tonics = plan.tonics(_SPAN)
    bar_seconds = len(figure) * plan.seconds
    for bar in range(bars):
        root = progression[bar % len(progression)]
        key = plan.key(tonics[moving])
        chord = _fit(key.triad(root) + [key.pitch(root + 7)], key.tonic, key.tonic + _SPAN)
        for i, index in enumerate(figure):
            onset = bar * bar_seconds + i * plan.seconds
            writer.add(moving, [chord[index]], onset, plan.seconds)
        if holding:
            other = plan.key(tonics[holding])
            held = [other.pitch(root)] if holding == LEFT else other.triad(root)
            writer.add(
                holding,
                _fit(held, other.tonic, other.tonic + _SPAN),
                bar * bar_seconds,
                bar_seconds,
            )


def _melody(plan: _Plan, writer: _Writer) -> None:
    lead, bass_hand = _lead_hands(plan, either_leads=False)
    tonics = plan.tonics(_SPAN)
    key = plan.key(tonics[lead])
    weights = np.array(_MELODY_STEP_WEIGHTS, dtype=float) / sum(_MELODY_STEP_WEIGHTS)
    beats_per_bar = 4
    beats = _bars(plan, beats_per_bar) * beats_per_bar
    degree, beat = 0, 0
    while beat < beats:
        length = min(int(plan.rng.choice((1, 1, 1, 2))), beats - beat)
        writer.add(lead, [key.pitch(degree)], beat * plan.seconds, length * plan.seconds)
        beat += length
        step = int(plan.rng.choice(_MELODY_STEPS, p=weights))
        if not 0 <= degree + step <= 12:  # within the window: 12 degrees span at most 21
            step = -step
        degree += step
    if bass_hand:
        bass = plan.key(tonics[bass_hand])
        seconds = beats_per_bar * plan.seconds
        for bar in range(beats // beats_per_bar):
            root = _PROGRESSIONS[0][bar % len(_PROGRESSIONS[0])]
            writer.add(bass_hand, [bass.pitch(root)], bar * seconds, seconds)


def _chords(plan: _Plan, writer: _Writer) -> None:
    """Random diatonic triads, each in the inversion nearest the chord before (voice leading:
    the hand moves a few semitones, not a sixth), the first in a random one."""
    count = max(4, int(plan.length // plan.seconds))
    chord_hand, bass_hand = _lead_hands(plan, either_leads=False)
    tonics = plan.tonics(_SPAN)
    key = plan.key(tonics[chord_hand])
    roots = [0] + [int(r) for r in plan.rng.integers(0, 7, size=count - 2)] + [0]
    voiced = None
    for i, root in enumerate(roots):
        triad = key.triad(root)
        inversions = [
            _fit(triad[k:] + [p + 12 for p in triad[:k]], key.tonic, key.tonic + _SPAN)
            for k in range(3)
        ]
        if voiced is None:
            voiced = inversions[plan.rng.integers(3)]
        else:
            previous = voiced
            voiced = min(inversions, key=lambda v: sum(abs(a - b) for a, b in zip(v, previous)))
        onset = i * plan.seconds
        writer.add(chord_hand, voiced, onset, plan.seconds)
        if bass_hand:
            bass_key = plan.key(tonics[bass_hand])
            bass = bass_key.pitch(root)
            doubled = plan.rng.random() < 0.5 and bass + 12 <= bass_key.tonic + _SPAN
            writer.add(bass_hand, [bass, bass + 12] if doubled else [bass], onset, plan.seconds)


_GENERATORS = {
    "scale": _scale,
    "arpeggio": _arpeggio,
    "broken_chord": _broken_chord,
    "melody": _melody,
    "chords": _chords,
}


def etude(kind: str, seed: int) -> Score:
    """The etude of `kind` drawn from `seed`, named "etude_<kind>_<seed>".

    Raises:
        ScoreError: unknown kind, or a seed that is not a non-negative integer.
    """
    if kind not in _GENERATORS:
        raise ScoreError(f"unknown etude kind '{kind}'; kinds: {', '.join(ETUDE_KINDS)}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ScoreError(f"etude seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng([ETUDE_KINDS.index(kind), int(seed)])
    plan = _Plan(kind, rng)
    writer = _Writer()
    _GENERATORS[kind](plan, writer)
    return Score(tuple(writer.notes), name=f"etude_{kind}_{seed}")


def etudes(seed: int, count: int) -> list[Score]:
    """`count` etudes, the kinds in turn, each drawn from a seed derived from `seed`.

    Etude i is `etude(ETUDE_KINDS[i % 5], s)` with s from numpy's SeedSequence([seed, i]), so
    its name gives it back alone.
    """
    if count < 0:
        raise ScoreError(f"etude count must be >= 0, got {count}")
    seeds = [int(np.random.SeedSequence([seed, i]).generate_state(1)[0]) for i in range(count)]
    return [etude(ETUDE_KINDS[i % len(ETUDE_KINDS)], s) for i, s in enumerate(seeds)]

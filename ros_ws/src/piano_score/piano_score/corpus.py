"""music21's corpus as pieces for the piano: the training split, the held-out set, conversion.

The split (issue [pianist], item 4): a generalist may train on the works of five corpus folders,
`TRAINING_FOLDERS` (Bach's chorales, Palestrina's masses, the Essen folk songs, Ryan's Mammoth
Collection and O'Neill's Music of Ireland), and on nothing else of the corpus. It is judged on
`HELDOUT`, a fixed list of works from other folders. `training_pieces` and `heldout_pieces` are
the only ways to the two sets, and each checks its side of the split on every call.

Conversion (`convert`), with music21 (its corpus ships with the music21 wheel; nothing of it is
kept in this project):
    - parts: a score with a piano grand staff (exactly two PartStaffs) plays those staves only,
      the upper one in the right hand (a song plays its accompaniment); any other score plays
      all its parts, two parts by mean pitch (the higher in the right hand), more without hands
      (the fingering planner splits them by pitch, as for a MIDI file without hands);
    - times: ties merged (`stripTies`), seconds from the score's metronome marks (music21's
      120 quarter notes a minute where it has none), repeats not expanded;
    - the excerpt: from the first note, `excerpt_seconds` long; notes starting later are left
      out and notes sounding at the cut end there;
    - the keyboard: a pitch below A0 or above C8 moves by octaves onto it (counted); grace notes
      (no duration) are left out (counted); two parts or voices striking one key at once play it
      once (counted), and a note still sounding when another part strikes its key ends there (as
      a pianist plays it);
    - velocity 80 for every note (the keys' scores ignore velocity), no pedal, no fingers: the
      planner fingers the excerpt as any MIDI file (`Score.trajectory()`).
A file music21 cannot parse, or one without notes, raises `CorpusError` naming the work;
`convert_pieces` skips such works, counts and names them.
"""

import random
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from piano_score.notes import LEFT, RIGHT, Note, ScoreError
from piano_score.score import Score
from piano_score.trajectory import HIGHEST_MIDI_PITCH, LOWEST_MIDI_PITCH

TRAINING_FOLDERS = ("bach", "palestrina", "essenFolksong", "ryansMammoth", "oneills1850")
SCORE_SUFFIXES = (".mxl", ".xml", ".musicxml", ".krn", ".abc")  # not .rntxt: analyses
EXCERPT_SECONDS = 15.0
VELOCITY = 80
_DECIMALS = 6  # times rounded to a microsecond: equal onsets compare equal


class CorpusError(ScoreError):
    """A corpus work that cannot be converted, or a split that would leak held-out works."""


@dataclass(frozen=True, order=True)
class CorpusPiece:
    """A work of music21's corpus.

    Attributes:
        path: the file, relative to the corpus root, e.g. "bach/bwv66.6.mxl".
        number: the work's number inside a file of several (ABC collections), else None.
    """

    path: str
    number: int | None = None

    @property
    def folder(self) -> str:
        """The corpus folder the work lies in (its path's first part)."""
        return self.path.split("/", 1)[0]

    @property
    def name(self) -> str:
        """A file name for the work: "bach_bwv66.6", "essenFolksong_altdeu10_12"."""
        stem = str(Path(self.path).with_suffix("")).replace("/", "_")
        return stem if self.number is None else f"{stem}_{self.number}"


# The held-out set: what a generalist is judged on and never trains or is tuned on. Chosen for
# breadth against the training folders (chorales, Renaissance polyphony, folk tunes): solo
# piano music of four periods first, then chamber, vocal and folk music that has to be reduced
# to two hands. The project repertoire's Für Elise and the two Chopin pieces are not in the
# corpus; Chopin's Mazurka here is another piece. Every work converts and opens with notes for
# both hands, or a single line for the folk tune (docs/corpus.md lists them as converted).
HELDOUT = (
    CorpusPiece("mozart/k545/movement1_exposition.mxl"),  # piano sonata, Alberti bass
    CorpusPiece("cpebach/h186.mxl"),  # keyboard, Baroque/galant
    CorpusPiece("chopin/mazurka06-2.krn"),  # Romantic piano
    CorpusPiece("schumann_clara/polonaise_op1n1.mxl"),  # Romantic piano, dotted rhythms
    CorpusPiece("joplin/maple_leaf_rag.mxl"),  # ragtime: leaps in the left hand
    CorpusPiece("schoenberg/opus19/movement2.mxl"),  # atonal piano miniature
    CorpusPiece("schubert/Lindenbaum.xml"),  # song: its piano part
    CorpusPiece("handel/rinaldo/Lascia_chio_pianga.mxl"),  # aria: its keyboard part
    CorpusPiece("beach/prayer_of_a_tired_child.musicxml"),  # choral song: its piano part
    CorpusPiece("beethoven/opus18no1/movement1.mxl"),  # string quartet, four parts to two hands
    CorpusPiece("haydn/opus74no1/movement1.mxl"),  # string quartet
    CorpusPiece("monteverdi/madrigal.3.1.mxl"),  # five-voice madrigal (polyphony, not Palestrina)
    CorpusPiece("airdsAirs/book1.abc", 1),  # a folk air from a collection outside training
)


@dataclass(frozen=True)
class Conversion:
    """A converted excerpt and what conversion changed.

    Attributes:
        piece: the corpus work.
        score: the excerpt, named after the work.
        seconds_in_full: the whole work's length from its first note (repeats not expanded).
        octave_shifted: notes moved by octaves onto the keyboard.
        grace_dropped: grace notes left out.
        unisons_merged: notes struck by two parts or voices on one key at once, played once.
    """

    piece: CorpusPiece
    score: Score
    seconds_in_full: float
    octave_shifted: int = 0
    grace_dropped: int = 0
    unisons_merged: int = 0


@dataclass(frozen=True)
class Skipped:
    """A corpus work that could not be converted, and why."""

    piece: CorpusPiece
    reason: str


def corpus_root() -> Path:
    """The folder of music21's corpus (inside the installed music21)."""
    from music21 import common

    return Path(common.getCorpusFilePath())


_ABC_TUNE = re.compile(r"^X:\s*(\d+)", re.MULTILINE)


@cache
def corpus_works() -> tuple[CorpusPiece, ...]:
    """Every work of music21's corpus in a score format, sorted.

    A file is a work, but an ABC file of several tunes, each numbered by its X: field, holds a
    work per tune (music21's metadata lists the same works, and the collections themselves).
    """
    root = corpus_root()
    works = []
    for path in sorted(root.rglob("*")):
        if path.suffix.lower() not in SCORE_SUFFIXES or not path.is_file():
            continue
        relative = path.relative_to(root).as_posix()
        tunes = []
        if path.suffix.lower() == ".abc":
            tunes = _ABC_TUNE.findall(path.read_text(encoding="utf-8", errors="replace"))
        if len(tunes) > 1:
            works += [CorpusPiece(relative, int(tune)) for tune in tunes]
        else:
            works.append(CorpusPiece(relative))
    return tuple(works)


def check_training(pieces: Iterable[CorpusPiece]) -> None:
    """Raises AssertionError unless every piece lies in a training folder and is not held out;
    training code may call it on whatever it was given."""
    for piece in pieces:
        if piece.folder not in TRAINING_FOLDERS or piece in HELDOUT:
            raise AssertionError(f"{piece.path} is not in the training split")


def training_order(seed: int) -> Iterator[CorpusPiece]:
    """Every training work once, in an order drawn from `seed`.

    The folders take turns (bach, palestrina, essenFolksong, ryansMammoth, oneills1850, bach,
    ...; a folder whose works are used up drops out), each folder's works shuffled, so that a
    few hundred works are not mostly Essen folk songs (8,514 of the 13,313 training works).
    """
    by_folder = {folder: [] for folder in TRAINING_FOLDERS}
    for work in corpus_works():
        if work.folder in by_folder:
            by_folder[work.folder].append(work)
    shuffled = []
    for index, folder in enumerate(TRAINING_FOLDERS):
        works = by_folder[folder]
        random.Random(f"{seed}/{index}").shuffle(works)
        shuffled.append(works)
    for rank in range(max(len(works) for works in shuffled)):
        turn = [works[rank] for works in shuffled if rank < len(works)]
        check_training(turn)
        yield from turn


def training_pieces(seed: int, count: int) -> list[CorpusPiece]:
    """The first `count` works of `training_order(seed)`.

    Raises:
        CorpusError: count < 0 or more works than the training folders hold.
    """
    if count < 0:
        raise CorpusError(f"count must be >= 0, got {count}")
    order = training_order(seed)
    pieces = [work for _, work in zip(range(count), order)]
    if len(pieces) < count:
        raise CorpusError(f"the training folders hold {len(pieces)} works, asked for {count}")
    return pieces


def heldout_pieces() -> list[CorpusPiece]:
    """The held-out works (`HELDOUT`), checked to lie outside the training folders."""
    for piece in HELDOUT:
        if piece.folder in TRAINING_FOLDERS:
            raise AssertionError(f"held-out {piece.path} lies in training folder {piece.folder}")
    return list(HELDOUT)


def _parse(piece: CorpusPiece):
    from music21 import converter

    path = corpus_root() / piece.path
    if not path.is_file():
        raise CorpusError(f"{piece.name}: no file {piece.path} in music21's corpus")
    try:
        # storePickle=False: no cache written behind the caller's back
        return converter.parse(path, number=piece.number, forceSource=True, storePickle=False)
    except Exception as error:  # noqa: BLE001 - music21 raises many types on a bad file
        raise CorpusError(
            f"{piece.name}: music21 cannot parse {piece.path} ({type(error).__name__}: {error})"
        ) from None


def _played_parts(stream) -> tuple[list, list[str | None]]:
    """The parts played and the hand of each (module doc)."""
    from music21 import stream as streams

    parts = list(stream.parts) if hasattr(stream, "parts") and stream.parts else [stream]
    staves = [p for p in parts if isinstance(p, streams.PartStaff)]
    if len(staves) == 2:
        return staves, [RIGHT, LEFT]
    if len(parts) == 2:
        means = [_mean_pitch(p) for p in parts]
        return parts, [RIGHT, LEFT] if means[0] >= means[1] else [LEFT, RIGHT]
    return parts, [None] * len(parts)


def _mean_pitch(part) -> float:
    pitches = [p.midi for n in part.recurse().notes for p in n.pitches]
    return sum(pitches) / len(pitches) if pitches else 0.0


def _onto_keyboard(pitch: int) -> int:
    while pitch < LOWEST_MIDI_PITCH:
        pitch += 12
    while pitch > HIGHEST_MIDI_PITCH:
        pitch -= 12
    return pitch


def convert(piece: CorpusPiece, excerpt_seconds: float = EXCERPT_SECONDS) -> Conversion:
    """The work's opening `excerpt_seconds` as a two-hand piano Score (module doc).

    Raises:
        CorpusError: music21 cannot parse the file, it has no notes, or excerpt_seconds <= 0.
    """
    if not excerpt_seconds > 0:
        raise CorpusError(f"excerpt length must be > 0 s, got {excerpt_seconds}")
    return from_stream(_parse(piece), piece, excerpt_seconds)


def from_stream(stream, piece: CorpusPiece, excerpt_seconds: float) -> Conversion:
    """The opening `excerpt_seconds` of a parsed music21 score as `convert` makes it, named
    after `piece`.

    Raises:
        CorpusError: the stream has no notes.
    """
    from music21 import chord, note

    stripped = stream.stripTies()
    parts, hands = _played_parts(stripped)
    hand_of = {id(n): hand for part, hand in zip(parts, hands) for n in part.recurse().notes}
    raw, grace = [], 0  # raw: (onset, offset, pitch, hand)
    for entry in stripped.flatten().secondsMap:
        element = entry["element"]
        if id(element) not in hand_of or not isinstance(element, (note.Note, chord.Chord)):
            continue
        if element.duration.isGrace or entry["durationSeconds"] <= 0:
            grace += len(element.pitches)
            continue
        onset = entry["offsetSeconds"]
        offset = onset + entry["durationSeconds"]
        raw += [(onset, offset, p.midi, hand_of[id(element)]) for p in element.pitches]
    if not raw:
        raise CorpusError(f"{piece.name}: no notes in {piece.path}")

    start = min(r[0] for r in raw)
    end = start + excerpt_seconds
    seconds_in_full = max(r[1] for r in raw) - start
    shifted = sum(_onto_keyboard(r[2]) != r[2] for r in raw if r[0] < end)
    by_key: dict[int, list[tuple[float, float, str | None]]] = {}
    for onset, offset, pitch, hand in raw:
        if onset < end:
            key = _onto_keyboard(pitch)
            times = (round(onset - start, _DECIMALS), round(min(offset, end) - start, _DECIMALS))
            by_key.setdefault(key, []).append((*times, hand))
    notes, merged = [], 0
    for key, struck in by_key.items():
        struck.sort(key=lambda s: (s[0], -s[1]))
        kept = []
        for onset, offset, hand in struck:
            if kept and kept[-1][0] == onset:
                merged += 1  # the same key struck at once: the longer note (first) stays
                continue
            if kept and kept[-1][1] > onset:
                kept[-1] = (kept[-1][0], onset, kept[-1][2])  # struck again: the last one ends
            kept.append((onset, offset, hand))
        notes += [Note(key, onset, offset, VELOCITY, hand) for onset, offset, hand in kept]
    return Conversion(
        piece=piece,
        score=Score(tuple(notes), name=piece.name),
        seconds_in_full=round(seconds_in_full, 3),
        octave_shifted=shifted,
        grace_dropped=grace,
        unisons_merged=merged,
    )


def convert_pieces(
    pieces: Iterable[CorpusPiece],
    excerpt_seconds: float = EXCERPT_SECONDS,
    count: int | None = None,
) -> tuple[list[Conversion], list[Skipped]]:
    """Converts works in turn, skipping (and naming) those that cannot be converted.

    Args:
        pieces: the works, e.g. `training_order(seed)` or `heldout_pieces()`.
        excerpt_seconds: the excerpt's length.
        count: stop after this many conversions; None converts all the works.
    """
    converted, skipped = [], []
    for piece in pieces:
        if count is not None and len(converted) >= count:
            break
        try:
            converted.append(convert(piece, excerpt_seconds))
        except CorpusError as error:
            skipped.append(Skipped(piece, str(error)))
    return converted, skipped

"""Standard MIDI files (types 0 and 1) to and from `Score`, with mido.

Reading:
    - tempo: set_tempo events of every track form one tempo map (120 bpm until the first);
    - notes: note_on with velocity > 0 opens a note; note_off, or note_on with velocity 0, closes
      the oldest open note of that track, channel and pitch (so overlapping notes of one pitch
      keep their own ends); a note left open ends at its track's end;
    - sustain: control_change 64 of any track and channel;
    - hand of a note: its finger's hand (see the fingering convention), else its track's name
      ("right"/"left", or a name with the word right or left, "rh"/"lh"), else, when exactly two
      (track, channel) parts hold notes, the part of higher mean pitch is the right hand; else
      none (the planner assigns hands by pitch later).

Writing, the convention this project uses to carry hands and fingers:
    - type 1, 960 ticks per beat at a constant 120 bpm (1920 ticks per second);
    - track 0 is named after the piece and holds the tempo;
    - one track per hand named "right" / "left" (and "unassigned" for notes without a hand), all
      on channel 0;
    - the CC64 sustain events are on the first of these note tracks (channel 0): readers that
      gather control changes per instrument (pretty_midi, note_seq and so RoboPianist) drop
      those of a track without notes; a score without notes keeps them on track 0;
    - the finger of a note is a text meta event "finger:<pitch>:<finger 0..9>" at the tick of its
      note_on, in its track.
    Loading a written file gives back pitches, velocities, hands, fingers and sustain exactly,
    and times to within half a tick (0.26 ms); notes of one pitch and hand that nest inside
    each other (impossible on one key) may swap their ends.
"""

import re
import warnings
from bisect import bisect_right
from collections import defaultdict, deque
from pathlib import Path

import mido

from piano_score.notes import (
    LEFT,
    RIGHT,
    SUSTAIN_CC,
    Note,
    ScoreError,
    SustainEvent,
    hand_of_finger,
    on_keyboard,
)
from piano_score.score import Score

TICKS_PER_BEAT = 960
TEMPO = 500_000  # microseconds per beat: 120 bpm
_TICKS_PER_SECOND = TICKS_PER_BEAT * 1_000_000 // TEMPO
_FINGER_TEXT = re.compile(r"finger:(\d+):(\d)")
_UNASSIGNED = "unassigned"


def _track_hand(name: str) -> str | None:
    words = set(re.findall(r"[a-z]+", name.lower()))
    if {"right", "rh"} & words and not {"left", "lh"} & words:
        return RIGHT
    if {"left", "lh"} & words and not {"right", "rh"} & words:
        return LEFT
    return None


class _TempoMap:
    """Ticks to seconds through the tempo changes, in exact integer arithmetic."""

    def __init__(self, changes: list[tuple[int, int]], ticks_per_beat: int):
        self.ticks, self.tempos, self.elapsed = [0], [TEMPO], [0]  # elapsed: tick * us/beat
        for tick, tempo in sorted(changes, key=lambda c: c[0]):
            self.elapsed.append(self.elapsed[-1] + (tick - self.ticks[-1]) * self.tempos[-1])
            self.ticks.append(tick)
            self.tempos.append(tempo)
        self.scale = 1_000_000 * ticks_per_beat

    def seconds(self, tick: int) -> float:
        k = bisect_right(self.ticks, tick) - 1
        return (self.elapsed[k] + (tick - self.ticks[k]) * self.tempos[k]) / self.scale


def _open_midi(path: Path) -> mido.MidiFile:
    try:
        midi = mido.MidiFile(path)
    except FileNotFoundError:
        raise ScoreError(f"{path}: no such file") from None
    except EOFError:
        raise ScoreError(f"{path}: empty or truncated MIDI file") from None
    except (OSError, ValueError, KeyError, IndexError, TypeError) as error:
        raise ScoreError(f"{path}: not a MIDI file ({error})") from None
    if midi.type == 2:
        raise ScoreError(f"{path}: MIDI type 2 (independent sequences) is not supported")
    if midi.ticks_per_beat <= 0:
        raise ScoreError(f"{path}: SMPTE time division is not supported")
    return midi


def read_midi(path: str | Path, *, drop_out_of_range: bool = False) -> Score:
    """A Score from a MIDI file of type 0 or 1 (module doc), named after the file.

    Args:
        path: the .mid file.
        drop_out_of_range: drop notes outside A0-C8 with a warning counting them, instead of
            failing.

    Raises:
        ScoreError: unreadable or malformed file, no notes, or notes off the keyboard.
    """
    path = Path(path)
    midi = _open_midi(path)
    tempo_changes = []
    for track in midi.tracks:
        tick = 0
        for message in track:
            tick += message.time
            if message.type == "set_tempo":
                tempo_changes.append((tick, message.tempo))
    tempo_map = _TempoMap(tempo_changes, midi.ticks_per_beat)

    raw = []  # (part, pitch, on tick, off tick, velocity)
    sustain, fingers, track_hands = [], {}, {}
    for index, track in enumerate(midi.tracks):
        open_notes: dict[tuple, deque] = defaultdict(deque)
        tick = 0
        for message in track:
            tick += message.time
            if message.type == "track_name" and index not in track_hands:
                track_hands[index] = _track_hand(message.name)
            elif message.type == "text" and (match := _FINGER_TEXT.fullmatch(message.text)):
                fingers[(index, tick, int(match.group(1)))] = int(match.group(2))
            elif message.type == "note_on" and message.velocity > 0:
                open_notes[(message.channel, message.note)].append((tick, message.velocity))
            elif message.type in ("note_on", "note_off"):
                started = open_notes.get((message.channel, message.note))
                if started:
                    on_tick, velocity = started.popleft()
                    raw.append(((index, message.channel), message.note, on_tick, tick, velocity))
            elif message.type == "control_change" and message.control == SUSTAIN_CC:
                sustain.append(SustainEvent(tempo_map.seconds(tick), message.value))
        for (channel, pitch), started in open_notes.items():
            for on_tick, velocity in started:
                raw.append(((index, channel), pitch, on_tick, tick, velocity))
    if not raw:
        raise ScoreError(f"{path}: no notes")

    off_keyboard = [r for r in raw if not on_keyboard(r[1])]
    if off_keyboard:
        if not drop_out_of_range:
            pitches = [r[1] for r in off_keyboard]
            raise ScoreError(
                f"{path}: {_count(len(off_keyboard))} outside the keyboard A0-C8 (MIDI pitches "
                f"{min(pitches)}..{max(pitches)}); drop them with --drop-out-of-range"
            )
        warnings.warn(f"{path}: dropped {_count(len(off_keyboard))} outside A0-C8", stacklevel=2)
        raw = [r for r in raw if on_keyboard(r[1])]
        if not raw:
            raise ScoreError(f"{path}: no notes on the keyboard")

    part_hands = _part_hands(raw, track_hands)
    notes = []
    for part, pitch, on_tick, off_tick, velocity in raw:
        finger = fingers.get((part[0], on_tick, pitch), -1)
        hand = hand_of_finger(finger) if finger >= 0 else part_hands[part]
        track_hand = track_hands.get(part[0])
        if finger >= 0 and track_hand not in (None, hand):
            raise ScoreError(
                f"{path}: finger {finger} ({hand} hand) on a note of track '{track_hand}'"
            )
        onset = tempo_map.seconds(on_tick)
        offset = tempo_map.seconds(off_tick)
        notes.append(Note(pitch, onset, offset, velocity, hand, finger))
    return Score(
        notes=tuple(notes),
        sustain=tuple(sustain),
        name=path.stem,
        num_dropped=len(off_keyboard),
    )


def _count(notes: int) -> str:
    return f"{notes} note" if notes == 1 else f"{notes} notes"


def _part_hands(raw: list, track_hands: dict) -> dict:
    """Hand of each (track, channel) part: the track's name, else the two-part pitch rule."""
    parts = sorted({r[0] for r in raw})
    hands = {part: track_hands.get(part[0]) for part in parts}
    if len(parts) == 2 and not any(hands.values()):
        mean = {
            p: sum(r[1] for r in raw if r[0] == p) / sum(r[0] == p for r in raw) for p in parts
        }
        high, low = sorted(parts, key=lambda p: mean[p], reverse=True)
        hands = {high: RIGHT, low: LEFT}
    return hands


def _tick(seconds: float) -> int:
    return round(seconds * _TICKS_PER_SECOND)


def _delta_track(events: list[tuple]) -> mido.MidiTrack:
    """A track from (tick, order, message) events, sorted and converted to delta times."""
    track = mido.MidiTrack()
    now = 0
    for tick, _, message in sorted(events, key=lambda e: (e[0], e[1])):
        track.append(message.copy(time=tick - now))
        now = tick
    track.append(mido.MetaMessage("end_of_track", time=0))
    return track


def write_midi(score: Score, path: str | Path) -> None:
    """Write a score as a standard MIDI file with this project's convention (module doc).

    Raises:
        ScoreError: the file cannot be written.
    """
    path = Path(path)
    midi = mido.MidiFile(type=1, ticks_per_beat=TICKS_PER_BEAT)
    conductor = [
        (0, 0, mido.MetaMessage("track_name", name=score.name)),
        (0, 0, mido.MetaMessage("set_tempo", tempo=TEMPO)),
    ]
    # Pedal changes sort before the notes of their tick, as on track 0 before.
    pedal = [
        (_tick(e.time), -1, mido.Message("control_change", control=SUSTAIN_CC, value=e.value))
        for e in score.sustain
    ]
    if not score.notes:
        conductor += pedal
    midi.tracks.append(_delta_track(conductor))
    for hand in (RIGHT, LEFT, None):
        notes = [n for n in score.notes if n.hand == hand]
        if not notes:
            continue
        events = [(0, -2, mido.MetaMessage("track_name", name=hand or _UNASSIGNED))]
        events += pedal
        pedal = []
        for note in notes:
            on, off = _tick(note.onset), _tick(note.offset)
            # At one tick: earlier notes end, then fingers and onsets, then zero-length ends.
            events.append((off, 0 if off > on else 3, mido.Message("note_off", note=note.pitch)))
            events.append(
                (on, 2, mido.Message("note_on", note=note.pitch, velocity=note.velocity))
            )
            if note.finger >= 0:
                text = f"finger:{note.pitch}:{note.finger}"
                events.append((on, 1, mido.MetaMessage("text", text=text)))
        midi.tracks.append(_delta_track(events))
    try:
        midi.save(path)
    except OSError as error:
        raise ScoreError(f"{path}: cannot write ({error.strerror or error})") from None

"""MIDI export and load: the lossless round trip, hands from tracks, and bad files."""

import mido
import numpy as np
import pytest

from piano_score.midi import TICKS_PER_BEAT
from piano_score.music import Note, Score, ScoreError, SustainEvent, export, load_score

HALF_TICK = 0.5 / (TICKS_PER_BEAT * 2)  # 120 bpm: 1920 ticks per second


def random_score(seed=0):
    """Both hands as lines of random notes, some without hand or finger, and pedal events."""
    rng = np.random.default_rng(seed)
    notes = []
    for hand, low, high, first_finger in (("right", 60, 100, 0), ("left", 24, 64, 5)):
        time = float(rng.uniform(0, 0.3))
        for _ in range(40):
            length = float(rng.uniform(0.0, 0.6))  # zero-length notes included
            finger = (
                int(rng.integers(first_finger, first_finger + 5)) if rng.random() < 0.8 else -1
            )
            notes.append(
                Note(int(rng.integers(low, high)), time, time + length,
                     int(rng.integers(1, 128)), hand, finger)
            )  # fmt: skip
            time += length + float(rng.uniform(0, 0.2))
    notes += [Note(int(p), 0.7 * i, 0.7 * i + 0.4, 64) for i, p in enumerate([70, 30, 108, 21])]
    sustain = [
        SustainEvent(float(t), int(v)) for t, v in zip([0.1, 2.0, 2.0, 5.5], [127, 0, 90, 30])
    ]
    return Score(tuple(notes), tuple(sustain), name="random")


def test_export_then_load_gives_the_score_back(tmp_path):
    score = random_score()
    path = tmp_path / "random.mid"
    export(score, path)
    loaded = load_score(path)
    assert len(loaded.notes) == len(score.notes)
    for a, b in zip(score.notes, loaded.notes):
        assert (a.pitch, a.velocity, a.hand, a.finger) == (b.pitch, b.velocity, b.hand, b.finger)
        assert abs(a.onset - b.onset) <= HALF_TICK and abs(a.offset - b.offset) <= HALF_TICK
    assert [e.value for e in loaded.sustain] == [127, 0, 90, 30]
    assert [e.time for e in loaded.sustain] == pytest.approx([0.1, 2.0, 2.0, 5.5], abs=HALF_TICK)


def test_the_written_file_follows_the_documented_convention(tmp_path):
    score = Score(
        (Note(60, 0.0, 0.5, 70, "right", 0), Note(48, 0.0, 1.0, 60, "left", 9), Note(72, 1, 2)),
        (SustainEvent(0.25, 127),),
        name="tiny",
    )
    path = tmp_path / "tiny.mid"
    export(score, path)
    midi = mido.MidiFile(path)
    assert midi.type == 1 and midi.ticks_per_beat == TICKS_PER_BEAT
    names = [next(m.name for m in t if m.type == "track_name") for t in midi.tracks]
    assert names == ["tiny", "right", "left", "unassigned"]
    texts = [m.text for t in midi.tracks for m in t if m.type == "text"]
    assert texts == ["finger:60:0", "finger:48:9"]
    # the pedal is on the first note track, where readers that keep control changes per
    # instrument (pretty_midi, note_seq, so RoboPianist) find it
    assert [m.type for m in midi.tracks[0] if m.type == "control_change"] == []
    assert [m.value for m in midi.tracks[1] if m.type == "control_change"] == [127]


def test_exported_debug_piece_keeps_its_trajectory(tmp_path):
    score = load_score("c_major_chord_progression")
    export(score, tmp_path / "chords.mid")
    a = score.trajectory(0.05)
    b = load_score(tmp_path / "chords.mid").trajectory(0.05)
    assert np.array_equal(a.keys, b.keys) and np.array_equal(a.key_fingers, b.key_fingers)


def test_hands_from_track_names(midi):
    tracks = [
        [(0, midi.name("Piano Left Hand")), (0, midi.on(72)), (480, midi.off(72))],
        [(0, midi.name("RH")), (0, midi.on(40)), (480, midi.off(40))],
        [(0, midi.name("voice")), (0, midi.on(50)), (480, midi.off(50))],
    ]
    hands = {n.pitch: n.hand for n in load_score(midi.write(tracks)).notes}
    assert hands == {72: "left", 40: "right", 50: None}


def test_two_unnamed_parts_are_hands_by_mean_pitch(midi):
    low_melody = [(0, midi.on(62)), (480, midi.off(62)), (480, midi.on(55)), (960, midi.off(55))]
    bass = [(0, midi.on(40)), (960, midi.off(40)), (960, midi.on(59)), (1440, midi.off(59))]
    score = load_score(midi.write([[], bass, low_melody]))
    assert {n.pitch: n.hand for n in score.notes} == {62: "right", 55: "right", 40: "left",
                                                      59: "left"}  # fmt: skip


def test_channels_of_one_track_are_parts(midi):
    events = [(0, midi.on(76, channel=0)), (480, midi.off(76, channel=0)),
              (0, midi.on(45, channel=1)), (480, midi.off(45, channel=1))]  # fmt: skip
    hands = {n.pitch: n.hand for n in load_score(midi.write([events], type=0)).notes}
    assert hands == {76: "right", 45: "left"}


def test_a_note_left_open_ends_with_its_track(midi):
    events = [(0, midi.on(60)), (0, midi.on(64)), (480, midi.off(64)),
              (960, mido.MetaMessage("end_of_track"))]  # fmt: skip
    notes = load_score(midi.write([events])).notes
    assert [(n.pitch, n.offset) for n in notes] == [(60, 1.0), (64, 0.5)]


def one_line_error(excinfo, *fragments):
    message = str(excinfo.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message
    return message


def test_not_a_midi_file(tmp_path):
    path = tmp_path / "notes.mid"
    path.write_text("these are not MIDI bytes")
    with pytest.raises(ScoreError) as excinfo:
        load_score(path)
    one_line_error(excinfo, str(path), "not a MIDI file")


@pytest.mark.parametrize("cut", [0, 20])
def test_empty_or_truncated_file(midi, cut):
    path = midi.write([[(0, midi.on(60)), (480, midi.off(60))]])
    path.write_bytes(path.read_bytes()[:cut])
    with pytest.raises(ScoreError) as excinfo:
        load_score(path)
    one_line_error(excinfo, str(path), "empty or truncated")


def test_a_file_without_notes(midi):
    path = midi.write([[(0, midi.tempo(90)), (0, midi.pedal(127))]])
    with pytest.raises(ScoreError) as excinfo:
        load_score(path)
    one_line_error(excinfo, str(path), "no notes")


def test_notes_off_the_keyboard_fail_or_are_dropped_with_a_count(midi):
    events = [(0, midi.on(60)), (480, midi.off(60)), (0, midi.on(12)), (480, midi.off(12)),
              (0, midi.on(120)), (480, midi.off(120))]  # fmt: skip
    path = midi.write([events])
    with pytest.raises(ScoreError) as excinfo:
        load_score(path)
    one_line_error(excinfo, str(path), "2 notes outside the keyboard", "12..120",
                   "drop them with --drop-out-of-range")  # fmt: skip
    with pytest.warns(UserWarning, match="dropped 2 notes outside A0-C8"):
        score = load_score(path, drop_out_of_range=True)
    assert [n.pitch for n in score.notes] == [60] and score.num_dropped == 2


def test_type_2_is_refused(tmp_path):
    midi = mido.MidiFile(type=2)
    midi.tracks.append(mido.MidiTrack([mido.Message("note_on", note=60, time=0)]))
    path = tmp_path / "type2.mid"
    midi.save(path)
    with pytest.raises(ScoreError) as excinfo:
        load_score(path)
    one_line_error(excinfo, str(path), "type 2")


def test_missing_file_and_unknown_piece():
    with pytest.raises(ScoreError) as excinfo:
        load_score("no/such/piece.mid")
    one_line_error(excinfo, "no/such/piece.mid", "no such file")
    with pytest.raises(ScoreError) as excinfo:
        load_score("no_such_piece")
    one_line_error(excinfo, "unknown piece 'no_such_piece'", "twinkle")


def test_export_to_an_unwritable_place(tmp_path):
    with pytest.raises(ScoreError) as excinfo:
        export(load_score("twinkle"), tmp_path / "missing_dir" / "out.mid")
    one_line_error(excinfo, "out.mid", "cannot write")


def test_exported_pedal_sits_on_a_track_with_notes_for_other_readers(tmp_path):
    """Read back with mido alone: every CC64 is on a track holding notes, channel 0, in time."""
    score = load_score("nocturne_op9_no2")
    path = tmp_path / "nocturne.mid"
    export(score, path)
    midi = mido.MidiFile(path)
    pedal = []
    for track in midi.tracks:
        has_notes = any(m.type == "note_on" for m in track)
        now = 0
        for message in track:
            now += message.time
            if message.type == "control_change" and message.control == 64:
                assert has_notes and message.channel == 0
                pedal.append((now, message.value))
    assert len(pedal) == len(score.sustain) > 0
    assert pedal == [(round(e.time * 1920), e.value) for e in score.sustain]


def test_exported_pedal_of_a_score_without_notes_stays_on_track_0(tmp_path):
    path = tmp_path / "pedal.mid"
    export(Score((), (SustainEvent(0.5, 127), SustainEvent(1.0, 0)), name="pedal"), path)
    midi = mido.MidiFile(path)
    assert [m.value for m in midi.tracks[0] if m.type == "control_change"] == [127, 0]

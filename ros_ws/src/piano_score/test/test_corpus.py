"""music21's corpus: the training split and the held-out set, and conversion to piano scores."""

import pytest
from music21 import chord, converter, meter, note, stream

from piano_score.corpus import (
    HELDOUT,
    TRAINING_FOLDERS,
    CorpusError,
    CorpusPiece,
    check_training,
    convert,
    convert_pieces,
    corpus_root,
    corpus_works,
    from_stream,
    heldout_pieces,
    training_order,
    training_pieces,
)
from piano_score.notes import LEFT, RIGHT, on_keyboard

# A small work of each training folder.
SMALL_TRAINING_WORKS = (
    CorpusPiece("bach/bwv66.6.mxl"),
    CorpusPiece("palestrina/Credo_67_c.krn"),
    CorpusPiece("essenFolksong/altdeu10.abc", 1),
    CorpusPiece("ryansMammoth/PaddyMilesFricasseeReel.abc"),
    CorpusPiece("oneills1850/0001-0050.abc", 1),
)
LONG = 10_000.0  # seconds: an excerpt that keeps the whole work


def test_the_small_works_cover_every_training_folder():
    assert sorted(w.folder for w in SMALL_TRAINING_WORKS) == sorted(TRAINING_FOLDERS)


def _struck_pitches(piece: CorpusPiece) -> int:
    """Pitches struck in the work, counted from music21's own notes (ties merged, grace notes
    left out), independently of the conversion's timing."""
    path = corpus_root() / piece.path
    parsed = converter.parse(path, number=piece.number, forceSource=True, storePickle=False)
    return sum(
        len(n.pitches) for n in parsed.stripTies().recurse().notes if not n.duration.isGrace
    )


@pytest.mark.parametrize("piece", SMALL_TRAINING_WORKS, ids=lambda p: p.folder)
def test_a_work_of_each_training_folder_converts_with_every_note_accounted_for(piece):
    whole = convert(piece, LONG)
    score = whole.score
    assert score.name == piece.name and score.notes
    assert score.notes[0].onset == 0.0 and all(on_keyboard(n.pitch) for n in score.notes)
    assert score.duration == pytest.approx(whole.seconds_in_full, abs=1e-3)
    assert len(score.notes) + whole.unisons_merged == _struck_pitches(piece)
    # No key is struck again while its note sounds: conversion ended the earlier note there.
    by_key = {}
    for n in score.notes:
        by_key.setdefault(n.pitch, []).append(n)
    for notes in by_key.values():
        assert all(a.offset <= b.onset for a, b in zip(notes, notes[1:]))

    excerpt = convert(piece, 6.0).score
    assert 0 < excerpt.duration <= 6.0 and all(n.onset < 6.0 for n in excerpt.notes)
    assert len(excerpt.notes) < len(score.notes)
    assert {(n.pitch, n.onset) for n in excerpt.notes} <= {(n.pitch, n.onset) for n in score.notes}


def test_a_chorale_plays_without_hands_and_a_grand_staff_by_staff():
    chorale = convert(CorpusPiece("bach/bwv66.6.mxl")).score
    assert {n.hand for n in chorale.notes} == {None}  # four parts: the planner splits them
    sonata = convert(CorpusPiece("mozart/k545/movement1_exposition.mxl")).score
    right = [n.pitch for n in sonata.notes if n.hand == RIGHT]
    left = [n.pitch for n in sonata.notes if n.hand == LEFT]
    assert right and left and len(right) + len(left) == len(sonata.notes)
    assert sum(right) / len(right) > sum(left) / len(left) + 7  # the upper staff is higher


def _part(*elements) -> stream.Part:
    part = stream.Part()
    part.append(meter.TimeSignature("4/4"))
    for element in elements:
        part.append(element)
    return part


def test_conversion_maps_onto_the_keyboard_and_counts_what_it_changed():
    low = note.Note("C0", quarterLength=1)  # MIDI 12, below A0
    high = note.Note("D9", quarterLength=1)  # MIDI 122, above C8: two octaves down
    grace = note.Note("E4").getGrace()
    upper = _part(low, grace, note.Note("E4", quarterLength=2), note.Note("G4", quarterLength=1))
    lower = _part(
        high, note.Note("E4", quarterLength=1), chord.Chord(["C3", "G3"], quarterLength=2)
    )
    score = stream.Score([upper, lower])
    converted = from_stream(score, CorpusPiece("test/made.xml"), 10.0)
    notes = [(n.pitch, n.onset, n.offset) for n in converted.score.notes]
    # 120 quarter notes a minute: a quarter is 0.5 s; the two E4s at 0.5 s are struck once.
    assert sorted(notes) == sorted(
        [(24, 0.0, 0.5), (98, 0.0, 0.5), (64, 0.5, 1.5), (67, 1.5, 2.0), (48, 1.0, 2.0),
         (55, 1.0, 2.0)]
    )  # fmt: skip
    assert converted.octave_shifted == 2
    assert converted.grace_dropped == 1
    assert converted.unisons_merged == 1


def test_a_work_that_cannot_be_converted_is_skipped_counted_and_named():
    missing = CorpusPiece("bach/no_such_chorale.mxl")
    with pytest.raises(CorpusError, match="bach_no_such_chorale: no file bach/no_such_chorale"):
        convert(missing)
    with pytest.raises(CorpusError, match="made: no notes"):
        from_stream(stream.Score([_part(note.Rest(quarterLength=4))]), CorpusPiece("made"), 5)
    with pytest.raises(CorpusError, match="excerpt length must be > 0"):
        convert(SMALL_TRAINING_WORKS[2], 0)
    converted, skipped = convert_pieces([missing, SMALL_TRAINING_WORKS[2]], 5.0)
    assert [c.piece for c in converted] == [SMALL_TRAINING_WORKS[2]]
    assert [s.piece for s in skipped] == [missing] and "no file" in skipped[0].reason
    converted, skipped = convert_pieces(SMALL_TRAINING_WORKS, 5.0, count=2)
    assert len(converted) == 2 and not skipped


def test_training_pieces_come_only_from_the_training_folders_and_never_the_held_out_set():
    works = corpus_works()
    allowed = {w for w in works if w.folder in TRAINING_FOLDERS}
    order = list(training_order(0))
    assert len(order) == len(set(order)) and set(order) == allowed  # each training work once
    assert not set(order) & set(HELDOUT)
    check_training(order)

    first = training_pieces(0, 20)
    assert first == order[:20] == training_pieces(0, 20)
    assert first != training_pieces(1, 20)
    assert [p.folder for p in first[:5]] == list(TRAINING_FOLDERS)  # the folders take turns
    with pytest.raises(CorpusError, match=f"hold {len(allowed)} works"):
        training_pieces(0, len(allowed) + 1)


def test_the_held_out_set_lies_outside_the_training_folders_and_is_in_the_corpus():
    heldout = heldout_pieces()
    assert len(heldout) >= 10 and len(set(heldout)) == len(heldout)
    assert not {p.folder for p in heldout} & set(TRAINING_FOLDERS)
    assert set(heldout) <= set(corpus_works())
    with pytest.raises(AssertionError, match="mozart/k545/movement1_exposition.mxl"):
        check_training([CorpusPiece("bach/bwv66.6.mxl"), heldout[0]])


@pytest.mark.parametrize("index", [0, len(HELDOUT) - 1])
def test_held_out_works_convert_to_fifteen_second_excerpts(index):
    converted = convert(HELDOUT[index])
    assert converted.score.notes and 14.0 <= converted.score.duration <= 15.0

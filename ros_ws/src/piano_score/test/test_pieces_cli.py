"""The pieces tool: training and held-out pieces written as MIDI files, read back with mido."""

import json

import mido
import pytest

from piano_score import pieces_cli
from piano_score.corpus import TRAINING_FOLDERS, training_pieces
from piano_score.etudes import etudes
from piano_score.music import load_score


def _notes_by_mido(path) -> list[tuple[str, int]]:
    """(track name, pitch) of every note_on in the file, read with mido alone."""
    midi = mido.MidiFile(path)
    assert midi.type == 1
    found = []
    for track in midi.tracks:
        name = next((m.name for m in track if m.type == "track_name"), "")
        found += [(name, m.note) for m in track if m.type == "note_on" and m.velocity > 0]
    return found


def test_train_writes_etudes_and_training_corpus_excerpts_as_readable_midi(tmp_path, capsys):
    out = tmp_path / "train"
    args = ["--split", "train", "--count", "4", "--seed", "1", "--seconds", "8", "--out", str(out)]
    assert pieces_cli.main(args) == 0
    manifest = json.loads((out / pieces_cli.MANIFEST).read_text())
    records = manifest["pieces"]
    expected_etudes = etudes(1, 2)
    expected_works = training_pieces(1, 2)
    assert [r["name"] for r in records] == [s.name for s in expected_etudes] + [
        w.name for w in expected_works
    ]
    assert [r["source"] for r in records] == ["etude", "etude"] + [
        f"corpus:{w.path}" for w in expected_works
    ]
    assert {r["source"].split(":")[1].split("/")[0] for r in records[2:]} <= set(TRAINING_FOLDERS)
    assert manifest["skipped"] == []
    assert sorted(p.name for p in out.glob("*.mid")) == sorted(r["file"] for r in records)
    for record, etude in zip(records, expected_etudes):
        read = _notes_by_mido(out / record["file"])
        assert sorted(read) == sorted((n.hand, n.pitch) for n in etude.notes)
        loaded = load_score(out / record["file"]).notes
        assert [(n.pitch, n.hand, n.finger) for n in loaded] == [
            (n.pitch, n.hand, n.finger) for n in etude.notes
        ]
        for got, want in zip(loaded, etude.notes):  # to within half a tick (midi.py)
            assert got.onset == pytest.approx(want.onset, abs=3e-4)
            assert got.offset == pytest.approx(want.offset, abs=3e-4)
    for record in records[2:]:
        read = _notes_by_mido(out / record["file"])
        assert len(read) == record["notes"] > 0
        assert record["right"] + record["left"] + record["unreachable"] >= record["notes"]
        assert 0 < load_score(out / record["file"]).duration <= 8.0
    printed = capsys.readouterr().out
    assert all(r["name"] in printed for r in records) and "wrote 4 pieces" in printed


def test_held_out_takes_no_training_options_and_bad_options_are_one_line_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        pieces_cli.main(["--split", "heldout", "--seed", "3", "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    assert "--seed: only with --split train" in capsys.readouterr().err
    args = ["--split", "train", "--etude-share", "2", "--out", str(tmp_path / "bad")]
    assert pieces_cli.main(args) == 2
    assert (
        capsys.readouterr().err.strip() == "pieces: error: --etude-share must be in 0..1, got 2.0"
    )
    assert not (tmp_path / "bad").exists()


def test_only_writes_the_pieces_named_and_refuses_a_name_not_in_the_split(tmp_path, capsys):
    args = ["--split", "train", "--count", "4", "--seed", "1", "--seconds", "8"]
    assert pieces_cli.main([*args, "--out", str(tmp_path / "all")]) == 0
    names = [
        r["name"]
        for r in json.loads((tmp_path / "all" / pieces_cli.MANIFEST).read_text())["pieces"]
    ]
    chosen = [names[3], names[0]]
    assert pieces_cli.main([*args, "--only", *chosen, "--out", str(tmp_path / "two")]) == 0
    records = json.loads((tmp_path / "two" / pieces_cli.MANIFEST).read_text())["pieces"]
    assert [r["name"] for r in records] == [names[0], names[3]]  # the split's order
    for record in records:  # the same piece as in the whole split
        assert (tmp_path / "two" / record["file"]).read_bytes() == (
            tmp_path / "all" / record["file"]
        ).read_bytes()
    capsys.readouterr()
    bad = [*args, "--only", names[0], "no_such_piece", "--out", str(tmp_path / "bad")]
    assert pieces_cli.main(bad) == 2
    assert capsys.readouterr().err.strip() == (
        "pieces: error: --only: no piece no_such_piece in this split"
    )
    assert not (tmp_path / "bad").exists()

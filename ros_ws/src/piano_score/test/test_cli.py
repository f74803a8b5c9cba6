"""The inspect and export tools, run as their entry points and as processes."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from piano_score import export_cli, inspect_cli
from piano_score.music import load_score
from piano_score.notes import pitch_from_name
from piano_score.repertoire import notation

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def with_package_on_path():
    """The environment, with this source tree first on PYTHONPATH for a child interpreter."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(PACKAGE_ROOT), env.get("PYTHONPATH")]))
    return env


def test_inspect_reports_a_piece_and_writes_its_piano_roll(tmp_path, capsys):
    png = tmp_path / "roll.png"
    assert inspect_cli.main(["polonaise_op40_no1", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    # what the transcription's hand-counted expect line says
    expect = dict(
        item.split("=") for item in notation("polonaise_op40_no1").directives["expect"].split()
    )
    seconds = float(expect["seconds"])
    assert f"duration     {seconds:.3f} s, {int(seconds * 20 + 1)} frames of 0.05 s" in out
    assert f"notes        {expect['notes']} (right " in out
    assert f"polyphony    {expect['polyphony']} notes at once" in out
    lowest, highest = expect["lowest"], expect["highest"]
    assert f"range        {lowest} ({pitch_from_name(lowest)}) to " in out
    assert f" ({pitch_from_name(highest)})" in out.split("range", 1)[1].splitlines()[0]
    assert "fingering    planned" in out
    assert "unreachable  none" in out
    assert png.read_bytes().startswith(PNG_SIGNATURE)


def test_inspect_writes_no_file_unless_asked(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert inspect_cli.main(["twinkle", "--fingering", "none"]) == 0
    out = capsys.readouterr().out
    assert "fingering    none" in out and "piano roll" not in out
    assert list(tmp_path.iterdir()) == []


def test_inspect_lists_unreachable_notes(midi, tmp_path, capsys):
    # Six notes struck together by one named hand: one is beyond five fingers.
    events = [(0, midi.name("right"))]
    for pitch in (60, 62, 64, 65, 67, 69):
        events += [(0, midi.on(pitch)), (480, midi.off(pitch))]
    path = midi.write([events], name="cluster.mid")
    assert inspect_cli.main([str(path), "--png", str(tmp_path / "c.png")]) == 0
    out = capsys.readouterr().out
    assert "unreachable  1\n  C4 at 0.000 s (right hand): more than 5 notes at once" in out


def test_export_writes_a_file_that_loads_back(tmp_path, capsys):
    out = tmp_path / "fur_elise.mid"
    assert export_cli.main(["fur_elise", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    original, loaded = load_score("fur_elise"), load_score(out)
    assert [(n.pitch, n.hand, n.finger) for n in loaded.notes] == [
        (n.pitch, n.hand, n.finger) for n in original.notes
    ]


def test_export_can_bake_planned_fingers(tmp_path):
    out = tmp_path / "nocturne.mid"
    assert export_cli.main(["nocturne_op9_no2", str(out), "--fingering", "planned"]) == 0
    loaded = load_score(out)
    assert all(n.finger >= 0 for n in loaded.notes)
    assert loaded.with_fingering().source == "annotated"


def bad_inputs(tmp_path, midi):
    not_midi = tmp_path / "letter.mid"
    not_midi.write_text("Dear Elise,")
    empty = tmp_path / "empty.mid"
    empty.write_bytes(b"")
    truncated = midi.write([[(0, midi.on(60)), (480, midi.off(60))]], name="cut.mid")
    truncated.write_bytes(truncated.read_bytes()[:25])
    silent = midi.write([[(0, midi.tempo(60))]], name="silent.mid")
    low = midi.write([[(0, midi.on(10)), (480, midi.off(10))]], name="low.mid")
    return [
        (str(not_midi), "letter.mid: not a MIDI file"),
        (str(empty), "empty.mid: empty or truncated MIDI file"),
        (str(truncated), "cut.mid: empty or truncated MIDI file"),
        (str(silent), "silent.mid: no notes"),
        (str(low), "low.mid: 1 note outside the keyboard A0-C8"),
        ("no_such_piece", "unknown piece 'no_such_piece'"),
        (str(tmp_path / "absent.mid"), "absent.mid: no such file"),
    ]


@pytest.mark.parametrize("tool", [inspect_cli, export_cli], ids=["inspect", "export"])
def test_bad_input_is_one_line_and_exit_code_2(tool, tmp_path, midi, capsys):
    for piece, problem in bad_inputs(tmp_path, midi):
        argv = (
            [piece, "--png", str(tmp_path / "x.png")] if tool is inspect_cli else [piece, "o.mid"]
        )
        assert tool.main(argv) == 2, piece
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and problem in err, err


def test_dropping_notes_off_the_keyboard_warns_with_a_count(midi, tmp_path, capsys):
    events = [(0, midi.on(10)), (480, midi.off(10)), (0, midi.on(60)), (480, midi.off(60))]
    path = midi.write([events], name="wide.mid")
    png = str(tmp_path / "w.png")
    assert inspect_cli.main([str(path), "--drop-out-of-range", "--png", png]) == 0
    captured = capsys.readouterr()
    assert "inspect: warning:" in captured.err and "dropped 1 note outside A0-C8" in captured.err
    assert "dropped      1 notes outside A0-C8" in captured.out


def test_the_out_of_range_hint_names_a_flag_that_works(midi, tmp_path, capsys):
    events = [(0, midi.on(10)), (480, midi.off(10)), (0, midi.on(60)), (480, midi.off(60))]
    path = str(midi.write([events], name="wide.mid"))
    for tool, argv in [(inspect_cli, [path]), (export_cli, [path, str(tmp_path / "o.mid")])]:
        assert tool.main(argv) == 2
        flag = re.search(r"drop them with (\S+)", capsys.readouterr().err).group(1)
        assert tool.main([*argv, flag]) == 0, flag


def test_a_bad_file_as_a_process_gives_no_traceback(tmp_path):
    bad = tmp_path / "bad.mid"
    bad.write_bytes(b"MThd\x00\x00")
    result = subprocess.run(
        [sys.executable, "-m", "piano_score.inspect_cli", str(bad)],
        capture_output=True, text=True, timeout=60, env=with_package_on_path(),
    )  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"inspect: error: {bad}: empty or truncated MIDI file"
    ]

"""The core modules import without rclpy and without side effects."""

import os
import subprocess
import sys
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1]

CORE_MODULES = [
    "piano_score.music",
    "piano_score.notes",
    "piano_score.score",
    "piano_score.midi",
    "piano_score.pig",
    "piano_score.notation",
    "piano_score.fingering",
    "piano_score.repertoire",
    "piano_score.trajectory",
    "piano_score.cli",
    "piano_score.inspect_cli",
    "piano_score.export_cli",
    "piano_score.etudes",
    "piano_score.corpus",
    "piano_score.pieces_cli",
]


def test_core_modules_import_in_a_fresh_interpreter_without_rclpy():
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in CORE_MODULES)
        + "assert 'rclpy' not in sys.modules, 'rclpy was imported'\n"
        + "assert 'matplotlib' not in sys.modules, 'matplotlib was imported'\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(PACKAGE_ROOT), env.get("PYTHONPATH")]))
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == "" and result.stderr == ""

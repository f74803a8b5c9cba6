"""The players installed with the package: loadable, small, each with its model card."""

import subprocess
import sys

from piano_policy import shipped
from piano_policy.envs import PIANO, make_env
from piano_policy.policy import Policy

MAX_BYTES = 5 * 1024 * 1024


def test_every_shipped_player_loads_for_its_piece_and_has_a_model_card():
    installed = shipped.available()
    assert installed, "no player ships"
    pieces = {name: piece for piece, name in shipped.PIECES.items()}
    for piece, name in shipped.PIECES.items():
        assert name in installed, f"{piece}'s player {name} is not installed"
    for name, checkpoint in installed.items():  # the generalist, and players no piece defaults to
        assert checkpoint.stat().st_size <= MAX_BYTES
        layout = make_env(PIANO, pieces.get(name, "twinkle"), {}, 0).layout
        policy = Policy.from_checkpoint(checkpoint, layout=layout)  # reads the piece's env
        card = checkpoint.with_suffix(".md").read_text()
        for section in ("## Command", "## Figures", "seed", "CPU"):
            assert section in card, (name, section)
        if policy.residual is not None:
            assert "residual" in card


def test_a_piece_plays_its_own_player_and_another_the_generalist_or_none():
    for piece, name in shipped.PIECES.items():
        assert shipped.player_for(piece) == shipped.path(name)
    other = shipped.player_for("a piece nobody trained for")
    generalist = shipped.path(shipped.GENERALIST)
    assert other == (generalist if generalist.exists() else None)


def test_the_shipped_command_lists_the_players_and_names_one_s_file():
    run = [sys.executable, "-m", "piano_policy.shipped"]
    listed = subprocess.run(run, capture_output=True, text=True, check=True).stdout
    for name in shipped.available():
        assert listed.count(f"{name}: plays") == 1
    name = next(iter(shipped.available()))
    one = subprocess.run([*run, name], capture_output=True, text=True, check=True).stdout
    assert one.strip() == str(shipped.path(name))
    missing = subprocess.run([*run, "nobody"], capture_output=True, text=True)
    assert missing.returncode == 2 and "no player 'nobody'" in missing.stderr

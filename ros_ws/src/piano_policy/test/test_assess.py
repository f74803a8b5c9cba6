"""assess: a player on every piece of a folder, scored as an evaluation episode."""

import json

import pytest
import torch

from piano_eval.episodes import play_episode
from piano_expert.expert import Expert
from piano_policy.assess import main
from piano_policy.envs import PIANO, make_env
from piano_policy.network_player import NetworkPlayer
from piano_policy.policy import Policy
from piano_score.etudes import etude
from piano_score.pieces_cli import Entry, write_pieces

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def pieces(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pieces")
    write_pieces(
        [Entry(etude("arpeggio", 1), "etude"), Entry(etude("scale", 2), "etude")], [], folder
    )
    return folder


def test_the_expert_and_a_checkpoint_score_as_their_own_episodes(pieces, small_network, tmp_path):
    files = sorted(pieces.glob("*.mid"))
    env = make_env(PIANO, str(files[0]), {}, seed=0)
    policy = Policy.fresh(env.layout, small_network("rnn"), seed=3)
    policy.save(tmp_path / "actor.pt")
    for who, player_of in (
        (
            ["--expert"],
            lambda piano, file: Expert(piano.task.trajectory, piano.physics),
        ),
        (
            ["--checkpoint", str(tmp_path / "actor.pt")],
            lambda piano, file: NetworkPlayer(policy, piano),
        ),
    ):
        out = tmp_path / "result.json"
        assert main(["--pieces", str(pieces), *who, "--json", str(out)]) == 0
        results = json.loads(out.read_text())
        means = []
        for file in files:
            piano = make_env(PIANO, str(file), {}, seed=0).unwrapped
            episode = play_episode(piano, player_of(piano, str(file)), seed=0)
            expected = episode.scores()
            assert results[file.stem]["key_f1"] == pytest.approx(expected["key_f1"])
            assert results[file.stem]["key_precision"] == pytest.approx(expected["key_precision"])
            means.append(expected["key_f1"])
            silent = [not frame.any() for frame in episode.goal_keys]
            assert results[file.stem]["silent_key_f1"] == pytest.approx(sum(silent) / len(silent))
        assert results["mean"]["key_f1"] == pytest.approx(sum(means) / len(means))
        assert results["mean"]["sustain_f1"] is None  # etudes have no pedal
    assert results["player"] == str(tmp_path / "actor.pt")


def test_a_checkpoint_of_another_width_of_goal_window_is_refused(
    pieces, small_network, tmp_path, capsys
):
    env = make_env(PIANO, "twinkle", {"n_steps_lookahead": 5}, seed=0)
    Policy.fresh(env.layout, small_network("mlp"), seed=0).save(tmp_path / "other.pt")
    assert main(["--pieces", str(pieces), "--checkpoint", str(tmp_path / "other.pt")]) == 2
    error = capsys.readouterr().err
    assert error.startswith("assess: error: ") and "is for observations of 685 values" in error

"""The main job end to end: ./scripts/play performs a short piece, records and reports it."""

import json
import os
from pathlib import Path

import yaml
from PIL import Image

from piano_policy import shipped


def test_play_records_scores_and_replays_a_performance(graph, tmp_path, twinkle_opening):
    piece, steps = twinkle_opening
    out = tmp_path / "run"
    result = graph.run("./scripts/play", "--piece", piece, "--out", out, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((out / "report.json").read_text())
    for key in ("key_precision", "key_recall", "key_f1", "sustain_f1", "steps"):
        assert key in report, report
    assert report["steps"] == steps and report["piece"] == "opening"
    assert report["key_f1"] > 0.5, report  # the expert plays most of the notes
    assert f"key F1 {report['key_f1']:.3f}" in result.stdout
    # no player of its own ships for this piece: the shipped generalist plays it
    generalist = shipped.path(shipped.GENERALIST)
    described = (
        f"playing {generalist} (residual, scale 1, correcting the expert's plan of '{piece}')"
    )
    assert f"[play] player: policy_node: {described}" in result.stdout
    [bag] = [p for p in out.iterdir() if (p / "metadata.yaml").exists()]
    assert list(bag.glob("*.mcap"))
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = {t["topic_metadata"]["name"] for t in metadata["topics_with_message_count"]}
    assert {"/piano/keyboard", "/piano/goal", "/piano/command", "/piano/joint_states"} <= topics
    assert (out / "evaluation" / "episode_0_piano_roll.png").stat().st_size > 0
    assert str(bag) in result.stdout and str(out / "report.json") in result.stdout

    film = graph.run(
        "ros2", "run", "piano_sim", "render", "--bag", bag, "--output", tmp_path / "film.gif",
        "--width", "64", "--height", "48", timeout=300,
    )  # fmt: skip
    assert film.returncode == 0, film.stderr
    assert Image.open(tmp_path / "film.gif").n_frames == steps + 1  # states 0..T

    again = tmp_path / "replay"
    replayed = graph.run("./scripts/play", "--replay", bag, "--out", again, timeout=300)
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    replay_report = json.loads((again / "report.json").read_text())
    for key in ("steps", "key_precision", "key_recall", "key_f1", "sustain_f1"):
        assert replay_report[key] == report[key], key


def test_a_fresh_residual_checkpoint_plays_the_expert_s_performance(
    graph, tmp_path, twinkle_opening
):
    from piano_policy.envs import PIANO, make_env
    from piano_policy.networks import NetworkConfig
    from piano_policy.policy import Policy
    from piano_policy.residual import Residual, zero_correction

    piece = str(twinkle_opening[0])
    policy = Policy.fresh(make_env(PIANO, piece, {}, 0).layout, NetworkConfig(), seed=0)
    zero_correction(policy.actor)  # it has learned nothing yet: the expert's commands
    policy.residual = Residual(0.1)
    policy.save(tmp_path / "residual.pt")
    reports, outputs = {}, {}
    for name, args in (("expert", ["--policy", "expert"]),
                       ("residual", ["--checkpoint", tmp_path / "residual.pt"])):  # fmt: skip
        out = tmp_path / name
        result = graph.run("./scripts/play", "--piece", piece, "--out", out, "--no-audio", *args,
                           timeout=300)  # fmt: skip
        assert result.returncode == 0, result.stdout + result.stderr
        reports[name], outputs[name] = json.loads((out / "report.json").read_text()), result.stdout
    assert "[play] player: expert_node: expert planned 'opening'" in outputs["expert"]
    assert "player: policy_node: playing" in outputs["residual"]
    described = f"(residual, scale 0.1, correcting the expert's plan of '{piece}')"
    assert described in outputs["residual"]
    assert reports["expert"]["key_f1"] > 0.5
    for key in ("key_precision", "key_recall", "key_f1", "wrong_notes", "missed_notes"):
        assert reports["residual"][key] == reports["expert"][key], key


def test_play_names_a_bad_piece(graph, tmp_path):
    result = graph.run("./scripts/play", "--piece", "no_such_piece", "--out", tmp_path / "run",
                       "--timeout", "60", timeout=300)  # fmt: skip
    assert result.returncode == 1
    assert "no performance took place" in result.stdout and "score_node exited: " in result.stdout
    assert "no_such_piece" in result.stdout.split("score_node exited: ")[1]


def test_play_without_the_expert_names_it_and_plays_nothing(graph, python, tmp_path):
    # A workspace in which piano_expert is not built: its prefix is not in the ament index.
    prefixes = graph.env["AMENT_PREFIX_PATH"].split(os.pathsep)
    graph.env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in prefixes if Path(p).name != "piano_expert"
    )
    out = tmp_path / "run"
    result = graph.run(python, "scripts/play.py", "--piece", "twinkle", "--policy", "expert",
                       "--out", out)  # fmt: skip
    assert result.returncode == 1, result.stdout + result.stderr
    assert "[play] no performance took place: not built: piano_expert expert_node" in (
        result.stdout
    )
    assert "F1" not in result.stdout and "policy_node" not in result.stdout
    assert not (out / "report.json").exists() and not (out / "bag").exists()


def played_as_in_process(graph, tmp_path, piece, *play_args, timeout) -> float:
    """Runs ./scripts/play with `play_args` (within `timeout` s) and checks that it played
    `piece` with its shipped player, at the F1 that player plays in process; returns that F1."""
    import torch

    from piano_eval.episodes import play_episode
    from piano_policy import shipped
    from piano_policy.envs import PIANO, make_env
    from piano_policy.network_player import NetworkPlayer

    checkpoint = shipped.player_for(piece)
    assert checkpoint == shipped.path(shipped.PIECES[piece])
    out = tmp_path / "run"
    result = graph.run("./scripts/play", *play_args, "--out", out, "--no-audio", timeout=timeout)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"[play] player: policy_node: playing {checkpoint}" in result.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["piece"] == piece
    env = make_env(PIANO, piece, {}, 0).unwrapped
    torch.set_num_threads(1)  # as the policy node runs it: other threads round differently
    in_process = play_episode(env, NetworkPlayer.from_checkpoint(checkpoint, env), seed=0)
    assert report["key_f1"] == in_process.scores()["key_f1"]
    return report["key_f1"]


def test_a_piece_with_its_own_shipped_player_plays_it_as_in_process(graph, tmp_path):
    piece = "c_major_scale_one_hand"  # the shortest piece with a player of its own
    f1 = played_as_in_process(graph, tmp_path, piece, "--piece", piece, timeout=300)
    assert f1 > 0.9


def test_the_main_job_plays_fur_elise_with_its_trained_network(graph, tmp_path):
    f1 = played_as_in_process(graph, tmp_path, "fur_elise", timeout=600)
    assert f1 > 0.6  # no flags: the main job

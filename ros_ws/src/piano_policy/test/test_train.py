import csv
import dataclasses
import re
import subprocess
import sys
import warnings

import docstring_parser
import numpy as np
import pytest
import torch

from piano_policy import checkpoint
from piano_policy.checkpoint import CheckpointError
from piano_policy.config import to_dict
from piano_policy.droq import DroQConfig
from piano_policy.learner import LearnerConfig
from piano_policy.networks import NetworkConfig
from piano_policy.policy import Policy
from piano_policy.train import TrainConfig, main, parse_config

SMALL = [
    "--hidden-dims",
    "32",
    "32",
    "--recurrent-size",
    "32",
    "--batch-size",
    "32",
    "--threads",
    "1",
    "--device",
    "cpu",
]
PENDULUM = ["--env", "gymnasium:Pendulum-v1", "--encoder", "mlp", "--warmup", "50", *SMALL]


def rows(run_dir):
    with open(run_dir / "metrics.csv", newline="") as file:
        return list(csv.DictReader(file))


def train_cli(env, *args):
    return subprocess.run(
        [sys.executable, "-m", "piano_policy.train", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def one_line(text: str) -> str:
    """tyro's help or error panel as one line: no box drawing, single spaces."""
    return " ".join(re.sub("[\u2500-\u257f]", " ", text).split())


def test_every_config_field_is_a_flag_with_its_docstring_and_default(capsys):
    with pytest.raises(SystemExit) as exit_status:
        main(["--help"])
    assert exit_status.value.code == 0
    result = capsys.readouterr()
    assert result.out.startswith("usage: train")
    text = one_line(result.out)
    # TrainConfig's own fields and those it inherits from LearnerConfig (shared with the node)
    for cls in (TrainConfig, LearnerConfig, NetworkConfig, DroQConfig):
        defaults = TrainConfig() if cls is LearnerConfig else cls()
        docs = {p.arg_name: p.description for p in docstring_parser.parse_from_object(cls).params}
        for field in dataclasses.fields(cls):
            redeclared = cls is LearnerConfig and field.name in TrainConfig.__annotations__
            if field.name not in cls.__annotations__ or redeclared:
                continue  # documented where train declares it
            value = getattr(defaults, field.name)
            if dataclasses.is_dataclass(value):
                continue
            assert docs.get(field.name), f"{cls.__name__}.{field.name} has no docstring"
            shown = " ".join(map(str, value)) if isinstance(value, tuple) else str(value)
            shown = "''" if value == "" else shown  # tyro quotes an empty string
            assert "--" + field.name.replace("_", "-") in text
            assert f"{' '.join(docs[field.name].split())} (default: {shown})" in text
    assert "--no-resume" in text and "{mlp,rnn,gru,lstm,attention}" in text


def test_pendulum_run_through_the_cli_leaves_a_checkpoint_and_metrics_then_resumes(
    tmp_path, subprocess_env, capsys
):
    out = tmp_path / "run"
    args = [*PENDULUM, "--steps", "300", "--eval-interval", "150", "--out", str(out)]
    result = train_cli(subprocess_env, *args)
    assert result.returncode == 0, result.stderr
    assert (out / "checkpoints" / "last.pt").is_file() and (out / "config.json").is_file()
    assert [int(r["step"]) for r in rows(out)] == [150, 300]
    assert float(rows(out)[1]["critic_loss"]) > 0 and float(rows(out)[1]["temperature"]) < 1

    resumed = train_cli(
        subprocess_env, "--out", str(out), "--resume", "--steps", "450", "--threads", "1"
    )
    assert resumed.returncode == 0, resumed.stderr
    assert [int(r["step"]) for r in rows(out)] == [150, 300, 450]
    # progress: a line per evaluation; the resume says where it starts
    assert "train: step 150/300, 100 updates: eval return" in result.stdout
    assert "train: resumed from step 300 (250 updates)" in resumed.stdout
    assert "train: step 450/450, 400 updates" in resumed.stdout
    state = checkpoint.load(out / "checkpoints" / "last.pt")
    assert state["training"]["step"] == 450
    # updates start at 50 transitions, after step 51: policies after 250 and 400 updates
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "last.pt",
        "replay-400.npz",
        "update_250.pt",
        "update_400.pt",
    ]
    policy = Policy.from_checkpoint(out / "checkpoints" / "last.pt")
    assert policy.act(np.zeros(3, np.float32)).shape == (1,)

    assert main(args) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert main(["--out", str(out), "--resume", "--encoder", "rnn"]) == 2
    assert "cannot change encoder" in capsys.readouterr().err


@pytest.mark.parametrize("num_envs", [1, 2])
def test_a_resumed_run_makes_the_same_updates_as_an_uninterrupted_one(tmp_path, num_envs):
    # Pendulum episodes last 200 steps: the cut at step 90 falls inside them
    common = [
        *PENDULUM,
        "--num-envs",
        str(num_envs),
        "--eval-interval",
        "80",
        "--seed",
        "7",
        "--warmup",
        "40",
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an episode that fails to replay warns
        assert main([*common, "--steps", "160", "--out", str(tmp_path / "whole")]) == 0
        assert main([*common, "--steps", "90", "--out", str(tmp_path / "cut")]) == 0
        assert main(["--out", str(tmp_path / "cut"), "--resume", "--steps", "160"]) == 0
    whole = checkpoint.load(tmp_path / "whole" / "checkpoints" / "last.pt")
    cut = checkpoint.load(tmp_path / "cut" / "checkpoints" / "last.pt")
    for name in whole["actor"]:
        assert torch.equal(whole["actor"][name], cut["actor"][name])
    critics = whole["training"]["agent"]["critics"]
    for name in critics:
        assert torch.equal(critics[name], cut["training"]["agent"]["critics"][name])
    assert (
        rows(tmp_path / "whole")[-1]["eval_episode_return"]
        == rows(tmp_path / "cut")[-1]["eval_episode_return"]
    )


def test_piano_run_scores_keys_and_pedal_and_resumes(tmp_path):
    out = tmp_path / "piano"
    args = [
        "--env",
        "piano",
        "--piece",
        "twinkle",
        "--encoder",
        "rnn",
        "--steps",
        "40",
        "--warmup",
        "20",
        "--eval-interval",
        "40",
        "--batch-size",
        "16",
        *SMALL[:4],
        *SMALL[6:],
        "--out",
        str(out),
    ]
    assert main(args) == 0
    row = rows(out)[-1]
    for name in ("key_precision", "key_recall", "key_f1"):
        assert 0.0 <= float(row[name]) <= 1.0
    assert row["sustain_f1"] == "nan"  # twinkle has no pedal: not applicable, not 1.0
    assert float(row["eval_episode_return"]) > 0  # the piano's rewards are positive
    assert main(["--out", str(out), "--resume", "--steps", "60"]) == 0
    assert [int(r["step"]) for r in rows(out)] == [40, 60]
    policy = Policy.from_checkpoint(out / "checkpoints" / "last.pt")
    assert policy.layout.size == 1130 and policy.network.encoder == "rnn"


def test_bad_flags_fail_with_an_error_naming_the_problem(tmp_path, capsys):
    assert main(["--env", "atari", "--out", str(tmp_path / "a")]) == 2
    assert "train: error: unknown env 'atari'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_status:  # a value the config rejects: a bad flag
        main([*PENDULUM, "--steps", "0", "--out", str(tmp_path / "b")])
    assert exit_status.value.code == 2
    assert "steps must be >= 1, got 0" in one_line(capsys.readouterr().err)
    with pytest.raises(SystemExit):  # a nested config's own check
        main([*PENDULUM, "--num-critics", "0", "--out", str(tmp_path / "b")])
    assert "num_critics and utd_ratio must be >= 1" in one_line(capsys.readouterr().err)
    assert main([*PENDULUM, "--encoder", "rnn", "--out", str(tmp_path / "c")]) == 2
    assert "use --encoder mlp" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main([*PENDULUM[:-2], "--device", "cuda", "--out", str(tmp_path / "d")]) == 2
        assert "no CUDA device" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_status:
        main(["--encoder", "cnn"])
    assert exit_status.value.code == 2
    assert "invalid choice 'cnn' for argument '--encoder'" in one_line(capsys.readouterr().err)


def test_a_checkpoint_of_the_version_before_utd_ratio_is_refused_with_the_reason(tmp_path):
    config = to_dict(TrainConfig(out=str(tmp_path)))
    config["droq"]["updates_per_step"] = config["droq"].pop("utd_ratio")
    checkpoint.save(tmp_path / "checkpoints" / "last.pt", {"training": {"config": config}})
    with pytest.raises(CheckpointError, match="another version.*updates_per_step"):
        parse_config(["--out", str(tmp_path), "--resume"])


def test_a_run_saved_on_another_kind_of_device_resumes_here(tmp_path):
    out = tmp_path / "run"
    assert main([*PENDULUM, "--steps", "60", "--eval-interval", "60", "--out", str(out)]) == 0
    last = out / "checkpoints" / "last.pt"
    payload = checkpoint.load(last)
    # the generators' states as a CUDA run saves them (Philox seed and offset, 16 bytes)
    cuda_state = torch.arange(16, dtype=torch.uint8)
    payload["training"]["explore"] = cuda_state
    payload["training"]["agent"]["generator"] = cuda_state
    checkpoint.save(last, payload)
    with pytest.warns(UserWarning, match="saved on another kind of device"):
        assert main(["--out", str(out), "--resume", "--steps", "80", "--device", "cpu"]) == 0
    assert checkpoint.load(last)["training"]["step"] == 80


def test_a_fresh_run_starts_from_its_initial_actor_and_refuses_one_that_does_not_fit(
    tmp_path, capsys
):
    from piano_policy.layout import ObservationLayout
    from piano_policy.train import Trainer

    layout = ObservationLayout((("observation", 3),))  # Pendulum-v1's
    network = NetworkConfig(encoder="mlp", hidden_dims=(32, 32), recurrent_size=32)
    student = tmp_path / "student.pt"
    Policy.fresh(layout, network, seed=7, action_dim=1).save(student)
    config, _ = parse_config(
        [*PENDULUM, "--initial-actor", str(student), "--out", str(tmp_path / "a")]
    )
    trainer = Trainer(config)
    try:
        trainer.start()
        saved = Policy.from_checkpoint(student).actor.state_dict()
        ours = trainer.learner.agent.actor.state_dict()
        assert all(torch.equal(ours[name], saved[name]) for name in saved)
    finally:
        trainer.close()
    wide = tmp_path / "wide.pt"
    Policy.fresh(layout, dataclasses.replace(network, hidden_dims=(64, 64)), 7, 1).save(wide)
    assert main([*PENDULUM, "--initial-actor", str(wide), "--out", str(tmp_path / "b")]) == 2
    error = capsys.readouterr().err
    assert f"train: error: {wide} has another architecture: hidden_dims=(64, 64)" in error

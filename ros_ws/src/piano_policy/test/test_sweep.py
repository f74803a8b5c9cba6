"""Sweeps through a real local Ray (subprocesses of the ``sweep`` CLI) and their rliable report."""

import csv
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from piano_policy.report import report
from piano_policy.sweep import Sweep, SweepError

SWEEPS = Path(__file__).resolve().parents[4] / "sweeps"
# Pendulum (3 observations) with narrow nets: a trial of 300 steps takes seconds
TINY_BASE = {
    "env": "gymnasium:Pendulum-v1",
    "encoder": "mlp",
    "hidden_dims": [32, 32],
    "batch_size": 32,
    "warmup": 50,
    "eval_interval": 100,
    "checkpoint_interval": 50,
}


def write_sweep(path: Path, axes: dict, steps: int, **base) -> Path:
    spec = {"name": path.stem, "base": {**TINY_BASE, **base}, "axes": axes}
    path.write_text(yaml.safe_dump({**spec, "budget": {"steps": steps}}))
    return path


def sweep_cli(env, *args, **options):
    command = [sys.executable, "-m", "piano_policy.sweep", *map(str, args)]
    env = {**env, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(command, env=env, text=True, stdout=subprocess.PIPE, **options)


def snapshot(folder: Path) -> dict:
    """Every file of a folder: (mtime, sha256 of its bytes)."""
    return {
        str(p.relative_to(folder)): (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).digest())
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def status(folder: Path) -> dict | None:
    path = folder / "status.json"
    return json.loads(path.read_text()) if path.exists() else None


@pytest.fixture(scope="module")
def resumed_sweep(tmp_path_factory, subprocess_env):
    """A sweep of 2 configurations x 2 seeds, its runner killed (SIGTERM) once the first trial
    is done and the second has a checkpoint, then run again with --resume.

    Returns (sweep dir, the finished trial's files at the kill, the killed trial, outputs)."""
    root = tmp_path_factory.mktemp("sweep")
    env = subprocess_env
    # checkpoints from step 55 and 345 steps after: a kill lands mid-trial however slow Ray's
    # shutdown on a loaded machine
    axes = {"gamma": [0.84, 0.99], "seed": [0, 1]}
    file = write_sweep(
        root / "tiny.yaml", axes, steps=400, eval_interval=200, checkpoint_interval=5
    )
    out = root / "out"
    runner = sweep_cli(env, file, "--out", out, "--max-parallel", "1")
    first, second = out / "trials" / "gamma-0.84_seed-0", out / "trials" / "gamma-0.84_seed-1"
    deadline = time.monotonic() + 600  # Ray runs its workers niced: slow beside other load
    while not (status(first) and (second / "checkpoints" / "last.pt").exists()):
        assert runner.poll() is None and time.monotonic() < deadline, runner.stdout.read()
        time.sleep(0.05)
    finished = snapshot(first)
    runner.send_signal(signal.SIGTERM)
    killed_output = runner.communicate(timeout=60)[0]
    assert status(second) is None, "the second trial ended before the kill"
    resumed = sweep_cli(env, file, "--out", out, "--resume")
    resumed_output = resumed.communicate(timeout=180)[0]
    assert resumed.returncode == 0, resumed_output
    return out, finished, second, killed_output, resumed_output


def test_a_killed_sweep_resumes_only_its_missing_trials(resumed_sweep):
    out, finished, killed, killed_output, resumed_output = resumed_sweep
    trials = sorted(p.name for p in (out / "trials").iterdir())
    assert trials == [f"gamma-{g}_seed-{s}" for g in ("0.84", "0.99") for s in (0, 1)]
    assert all(status(out / "trials" / t)["state"] == "done" for t in trials)
    # the trial done before the kill is untouched: same files, same bytes, same mtimes
    assert snapshot(out / "trials" / "gamma-0.84_seed-0") == finished
    # the killed one went on from its checkpoint; every trial has each evaluation once
    assert "train: resumed from step" in (killed / "trial.log").read_text()
    # a local Ray runs its trials at the runner's niceness, not Ray's default of 15
    assert f"niceness {os.nice(0)}," in (killed / "trial.log").read_text()
    for trial in trials:
        with open(out / "trials" / trial / "metrics.csv", newline="") as file:
            assert [int(r["step"]) for r in csv.DictReader(file)] == [200, 400]
    # the progress lines
    assert "sweep tiny: 1/4 done, 1 running, 0 failed, 2 pending" in killed_output
    assert "sweep tiny: 1/4 done, 0 running, 0 failed, 3 pending" in resumed_output
    assert resumed_output.rstrip().endswith("sweep tiny: 4/4 done, 0 running, 0 failed, 0 pending")


def test_the_report_intervals_are_rliables_on_the_trials_numbers(resumed_sweep):
    from rliable import library, metrics
    from scipy import stats

    out = resumed_sweep[0]
    result = report(out, reps=300, seed=1)
    # the trials' own critic losses at step 400, read back from their metrics.csv
    losses = []
    for seed in (0, 1):
        with open(out / "trials" / f"gamma-0.99_seed-{seed}" / "metrics.csv", newline="") as f:
            losses.append(
                next(float(r["critic_loss"]) for r in csv.DictReader(f) if r["step"] == "400")
            )
    steps, estimate = result["curves"]["critic_loss"]["gamma=0.99"]
    column = list(steps).index(400)
    np.random.seed(7)  # rliable's bootstrap draws from numpy's global generator
    point, interval = library.get_interval_estimates(
        {"x": np.array(losses)[:, None]},
        lambda x: np.array([metrics.aggregate_iqm(x)]),
        reps=300,
    )
    # two seeds: every resample's IQM is one of the two losses or their mean, so the 95 %
    # percentile interval is [min, max] whatever the draws
    assert estimate[:, column] == pytest.approx([point["x"][0], *interval["x"][:, 0]])
    assert estimate[1:, column] == pytest.approx([min(losses), max(losses)])
    assert estimate[0, column] == pytest.approx(stats.trim_mean(losses, 0.25))
    assert estimate[0, column] == pytest.approx(np.mean(np.sort(losses)))  # IQM of 2 = mean
    # the final table, the probabilities of improvement and the figure
    text = (out / "report.md").read_text()
    assert "| gamma=0.84 | 2 |" in text and "| gamma=0.99 | 2 |" in text
    assert "key F1 | key precision | key recall" in text
    assert "| gamma=0.84 | gamma=0.99 | eval return |" in text
    assert "Fewer than 3 seeds in gamma=0.84; gamma=0.99" in text
    (key,) = [k for k in result["improvement"] if k.endswith("| eval return")]
    p, low, high = result["improvement"][key]
    assert 0 <= low <= p <= high <= 1
    assert (out / "curves.png").stat().st_size > 10_000
    with open(out / "intervals.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert {r["metric"] for r in rows} >= {"train_episode_return", "critic_loss", "actor_loss"}
    # same seed, same numbers
    again = report(out, reps=300, seed=1)["curves"]["critic_loss"]["gamma=0.99"][1]
    assert np.array_equal(again, estimate)


def test_a_failing_trial_is_reported_and_the_others_finish(tmp_path, subprocess_env):
    # rnn needs a goal window that Pendulum lacks (fails in its Ray task); gamma 1.5 is refused
    # by the config before any task starts
    axes = {"encoder": ["mlp", "rnn"], "gamma": [0.84, 1.5]}
    file = write_sweep(tmp_path / "failing.yaml", axes, steps=100)
    runner = sweep_cli(subprocess_env, file, "--out", tmp_path / "out")
    output = runner.communicate(timeout=180)[0]
    assert runner.returncode == 1, output
    trials = tmp_path / "out" / "trials"
    assert status(trials / "encoder-mlp_gamma-0.84")["state"] == "done"
    rnn = status(trials / "encoder-rnn_gamma-0.84")
    assert rnn["state"] == "failed" and "no 'goal' part" in rnn["error"]
    assert "no 'goal' part" in (trials / "encoder-rnn_gamma-0.84" / "trial.log").read_text()
    for encoder in ("mlp", "rnn"):
        error = status(trials / f"encoder-{encoder}_gamma-1.5")["error"]
        assert "gamma must be in [0, 1], got 1.5" in error
        assert f"sweep: trial encoder-{encoder}_gamma-1.5 failed: ConfigError: gamma" in output
    assert "sweep failing: 1/4 done, 0 running, 3 failed, 0 pending" in output


def test_unknown_fields_and_keys_are_refused_naming_them(tmp_path):
    bad = write_sweep(tmp_path / "bad.yaml", {"discount": [0.84]}, steps=100)
    with pytest.raises(SweepError, match="axes: unknown train field 'discount'"):
        Sweep.load(bad)
    typo = write_sweep(tmp_path / "typo.yaml", {"utd_ration": [1, 2]}, steps=100)
    with pytest.raises(
        SweepError, match=r"unknown train field 'utd_ration' \(did you mean utd_ratio"
    ):
        Sweep.load(typo)
    typo.write_text("kind: refit\n")
    with pytest.raises(
        SweepError, match="unknown kind 'refit' \\(known: train, refine, distill\\)"
    ):
        Sweep.load(typo)
    typo.write_text("kind: refine\nbase: {piece: twinkle}\n")
    with pytest.raises(SweepError, match="a refine sweep sets initial_actor"):
        Sweep.load(typo)
    typo.write_text("kind: refine\naxes: {initial_actor: [a.pt, b.pt]}\n")
    assert [t.name for t in Sweep.load(typo).trials()] == [
        "initial_actor-a.pt",
        "initial_actor-b.pt",
    ]
    typo.write_text("kind: train\naxis: {seed: [0]}\n")
    with pytest.raises(SweepError, match="unknown sweep keys axis"):
        Sweep.load(typo)
    typo.write_text("kind: train\nbase: {out: here}\n")
    with pytest.raises(SweepError, match="base: out is set by the sweep runner"):
        Sweep.load(typo)


def test_fields_by_name_or_dotted_path_reach_the_nested_configs(tmp_path):
    file = write_sweep(tmp_path / "nested.yaml", {"droq.gamma": [0.69], "encoder": ["gru"]}, 10)
    sweep = Sweep.load(file)
    (trial,) = sweep.trials()
    config = sweep.config(trial, tmp_path / "trial")
    assert (trial.name, config.droq.gamma, config.network.encoder) == (
        "gamma-0.69_encoder-gru",
        0.69,
        "gru",
    )
    assert (config.steps, config.threads, config.device, config.out) == (
        10,
        1,
        "cpu",
        str(tmp_path / "trial"),
    )
    assert config.network.hidden_dims == (32, 32)


@pytest.mark.parametrize(
    "name, trials", [("seed_fig3_6", 30), ("cpu_seed_question", 18), ("encoders", 12), ("tiny", 4)]
)
def test_the_sweep_files_expand_to_valid_trials(tmp_path, name, trials):
    sweep = Sweep.load(SWEEPS / f"{name}.yaml")
    expanded = sweep.trials()
    assert len(expanded) == trials
    for trial in expanded:
        sweep.config(trial, tmp_path / trial.name)  # every trial's config is valid
    # each file says how to run it and on what
    text = (SWEEPS / f"{name}.yaml").read_text()
    assert f"sweep sweeps/{name}.yaml" in text and "hardware" in text.lower()


def test_distill_trials_run_resume_and_are_reported_against_the_teacher_labels(
    tmp_path, twinkle_opening
):
    from piano_policy.config import to_dict
    from piano_policy.sweep import Runner, run_trial

    spec = {
        "name": "students",
        "kind": "distill",
        "base": {"piece": str(twinkle_opening[0]), "episodes_per_round": 1,
                 "updates_per_round": 5, "batch_size": 16, "hidden_dims": [8]},
        "axes": {"seed": [0, 1], "encoder": ["mlp", "rnn"]},
        "budget": {"rounds": 2},
    }  # fmt: skip
    (tmp_path / "students.yaml").write_text(yaml.safe_dump(spec))
    sweep = Sweep.load(tmp_path / "students.yaml")
    out = tmp_path / "out"
    runner = Runner(sweep, out)
    runner.prepare(resume=False)
    configs = {t.name: to_dict(sweep.config(t, t.folder(out))) for t in sweep.trials()}
    for trial in sweep.trials():  # in process, as a Ray worker runs them
        folder = trial.folder(out)
        done = run_trial(sweep.kind, configs[trial.name], str(folder))
        assert done["state"] == "done", (folder / "trial.log").read_text()
    first = sweep.trials()[0]
    rounds = (first.folder(out) / "metrics.csv").read_text()
    assert run_trial(sweep.kind, configs[first.name], str(first.folder(out)))["state"] == "done"
    assert (first.folder(out) / "metrics.csv").read_text() == rounds  # no round played again

    result = report(out, reps=200)
    assert set(result["curves"]) == {"key_f1", "key_precision", "key_recall", "loss"}
    steps, _ = result["curves"]["key_f1"]["encoder=mlp"]
    labels = [int(row["labels"]) for row in csv.DictReader(rounds.splitlines())]
    assert list(steps) == labels and labels[1] == 2 * labels[0]  # one point per round
    with (out / "intervals.csv").open() as file:
        assert next(csv.reader(file))[:3] == ["configuration", "metric", "labels"]
    text = (out / "report.md").read_text()
    assert "| encoder=mlp | 2 |" in text and "best key F1 over rounds" in text

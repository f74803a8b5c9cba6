"""Sweeps: a grid of trials run on Ray, ``sweep SWEEP.yaml [--address ADDR] [--resume]``.

A sweep file names the kind of trial, its base configuration, the axes and the budget::

    kind: train                   # a key of KINDS: train, refine or distill
    base:                         # fields of the kind's config (its flag names)
      piece: twinkle
      eval_interval: 10000
    axes:                         # the grid: every combination is a trial
      encoder: [mlp, rnn]
      gamma: [0.69, 0.84, 0.99]
      seed: [0, 1, 2]
    budget: {steps: 200000}
    resources: {num_cpus: 1, num_gpus: 0}   # what each trial asks Ray for

Fields are named as the kind's command line names them (``gamma``, ``encoder``; the nested
configs' fields by their own names) or by their dotted path (``droq.gamma``). The sweep directory
(``--out``, by default ``runs/sweeps/<file stem>``) holds ``sweep.json`` (the sweep and its
trials) and ``trials/<name>/`` per trial: the kind's own output (``config.json``,
``metrics.csv`` and, for train and refine, ``checkpoints/``; for distill, ``rounds/`` and
``state.pt``), ``trial.log`` (what the trial printed) and, once it ended,
``status.json`` (``done``, or ``failed`` with the error). ``--resume`` runs only the trials
without a ``done`` status; a killed trial goes on from its checkpoint (a distill trial from
its last finished round).

Each trial is a Ray task with one torch thread: a local Ray by default, the cluster at
``--address`` otherwise (every node needs this workspace installed and sourced).
"""

import argparse
import contextlib
import dataclasses
import difflib
import fcntl
import itertools
import json
import logging
import os
import re
import shutil
import signal
import sys
import time
import traceback
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml

from piano_policy import checkpoint
from piano_policy.config import ConfigError, from_dict, to_dict
from piano_policy.distill import DistillConfig, Distiller
from piano_policy.train import TrainConfig, resume_payload, train

SWEEP_KEYS = ("name", "kind", "base", "axes", "budget", "resources")
# Fields the runner sets for every trial: a sweep file may not.
RUNNER_FIELDS = frozenset({"out", "resume"})
DONE, FAILED = "done", "failed"


class SweepError(ValueError):
    """Raised when a sweep file or a sweep directory is unusable."""


@dataclass(frozen=True)
class Kind:
    """A kind of trial: its config dataclass and the function that runs one (afresh, or on
    from what a killed attempt left in ``config.out``)."""

    config: type
    run: Callable[[typing.Any], None]
    required: tuple[str, ...] = ()
    """fields the sweep file must set (in base or axes)"""


def run_train(config: TrainConfig) -> None:
    """A train trial: resumes from ``last.pt`` when there is one, else starts over."""
    payload = resume_payload(config)
    if payload is None:  # a killed attempt before its first checkpoint: its rows are stale
        out = Path(config.out)
        (out / "metrics.csv").unlink(missing_ok=True)
        shutil.rmtree(out / "tensorboard", ignore_errors=True)
    train(config, payload)


@dataclass(frozen=True)
class DistillTrial:
    """A distill trial's settings: the run's and its directory."""

    distill: DistillConfig = dataclasses.field(default_factory=DistillConfig)
    out: str = ""


def run_distill(trial: DistillTrial) -> None:
    """A distill trial: goes on after its last finished round when there is one."""
    out = Path(trial.out)
    distiller = Distiller(trial.distill, out, resume=True, device="auto")
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(to_dict(trial.distill), indent=2) + "\n")
    distiller.run(progress=False)


KINDS: dict[str, Kind] = {
    "train": Kind(TrainConfig, run_train),
    # DroQ from a distilled actor: train with its initial_actor (and, as wanted, the
    # demonstrations and a behaviour-cloning weight)
    "refine": Kind(TrainConfig, run_train, required=("initial_actor",)),
    "distill": Kind(DistillTrial, run_distill),
}


@dataclass(frozen=True)
class Trial:
    """One point of the grid."""

    name: str
    point: dict
    """the axes' values of this trial"""
    fields: dict
    """every field the sweep sets (base, point, budget), by dotted path"""

    def folder(self, sweep_dir: Path) -> Path:
        return sweep_dir / "trials" / self.name


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file."""

    name: str
    kind: str
    base: dict
    axes: dict
    budget: dict
    resources: dict

    @classmethod
    def load(cls, path: str | Path) -> "Sweep":
        """Reads and checks a sweep file.

        Raises:
            SweepError: it cannot be read, or names an unknown key, kind or field.
        """
        path = Path(path)
        try:
            spec = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as error:
            raise SweepError(f"cannot read sweep file {path}: {error}") from None
        if not isinstance(spec, dict):
            raise SweepError(f"{path}: a sweep file is a mapping of {', '.join(SWEEP_KEYS)}")
        unknown = sorted(set(spec) - set(SWEEP_KEYS))
        if unknown:
            raise SweepError(f"{path}: unknown sweep keys {', '.join(unknown)}")
        kind = spec.get("kind", "train")
        if kind not in KINDS:
            raise SweepError(f"{path}: unknown kind {kind!r} (known: {', '.join(KINDS)})")
        sections = {}
        for key in ("base", "axes", "budget", "resources"):
            sections[key] = spec.get(key) or {}
            if not isinstance(sections[key], dict):
                raise SweepError(f"{path}: {key} must be a mapping")
        resources = {"num_cpus": 1, "num_gpus": 0, **sections["resources"]}
        if set(resources) != {"num_cpus", "num_gpus"}:
            raise SweepError(f"{path}: resources takes num_cpus and num_gpus")
        paths = field_paths(KINDS[kind].config)
        resolved = {}
        for key in ("base", "axes", "budget"):
            resolved[key] = {}
            for name, value in sections[key].items():
                if name in RUNNER_FIELDS:
                    raise SweepError(f"{path}: {key}: {name} is set by the sweep runner")
                if name not in paths:
                    close = difflib.get_close_matches(name, paths, n=3)
                    hint = f" (did you mean {', '.join(close)}?)" if close else ""
                    raise SweepError(f"{path}: {key}: unknown {kind} field {name!r}{hint}")
                if key == "axes" and (not isinstance(value, list) or not value):
                    raise SweepError(f"{path}: axes: {name} needs a non-empty list of values")
                resolved[key][paths[name]] = value
        for name in KINDS[kind].required:
            if not any(paths[name] in resolved[key] for key in ("base", "axes")):
                raise SweepError(f"{path}: a {kind} sweep sets {name} (in base or axes)")
        return cls(spec.get("name", path.stem), kind, **resolved, resources=resources)

    def trials(self) -> list[Trial]:
        """The grid, in the axes' order (the last axis varies fastest)."""
        names = list(self.axes)
        trials = []
        for values in itertools.product(*self.axes.values()):
            point = dict(zip(names, values))
            name = "_".join(f"{n.split('.')[-1]}-{_slug(v)}" for n, v in point.items()) or "base"
            trials.append(Trial(name, point, {**self.base, **point, **self.budget}))
        duplicated = sorted({t.name for t in trials if [u.name for u in trials].count(t.name) > 1})
        if duplicated:
            raise SweepError(f"axis values give trials the same name: {', '.join(duplicated)}")
        return trials

    def config(self, trial: Trial, folder: Path):
        """The kind's config of a trial run in ``folder``: one torch thread and, without GPUs,
        the CPU, unless the sweep says otherwise.

        Raises:
            ConfigError: a value the config rejects.
        """
        cls = KINDS[self.kind].config
        fields = {"out": str(folder), **trial.fields}
        defaults = field_paths(cls)
        if "threads" in defaults:
            fields.setdefault(defaults["threads"], 1)
        if "device" in defaults:
            fields.setdefault(defaults["device"], "cuda" if self.resources["num_gpus"] else "cpu")
        nested: dict = {}
        for dotted, value in fields.items():
            *parents, name = dotted.split(".")
            level = nested
            for parent in parents:
                level = level.setdefault(parent, {})
            level[name] = value
        return from_dict(cls, nested)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def field_paths(cls: type) -> dict[str, str]:
    """Every field of a config dataclass by its name and by its dotted path -> dotted path
    (nested configs' fields included; their names are unique, as train's flags)."""
    paths = {}
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        kind = hints[field.name]
        if dataclasses.is_dataclass(kind):
            for name, path in field_paths(kind).items():
                dotted = f"{field.name}.{path}"
                paths[dotted] = dotted
                paths.setdefault(name, dotted)
        else:
            paths[field.name] = field.name
    return paths


def _slug(value) -> str:
    if isinstance(value, list):
        return "x".join(_slug(v) for v in value)
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", str(value)).strip("-") or "empty"


def read_status(folder: Path) -> dict | None:
    """A trial's status.json, None while it has not ended."""
    try:
        return json.loads((folder / "status.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None


def write_status(folder: Path, status: dict) -> None:
    text = json.dumps(status, indent=2)
    checkpoint.atomic_write(folder / "status.json", lambda f: f.write(text.encode()))


def run_trial(kind: str, config: dict, folder: str) -> dict:
    """Runs one trial (in a Ray worker): its output, log and status go to ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    started = time.time()
    with (
        (folder / "trial.log").open("a", buffering=1) as log,
        contextlib.redirect_stdout(log),
        contextlib.redirect_stderr(log),
    ):
        print(
            f"sweep: trial starts, pid {os.getpid()}, niceness {os.nice(0)}, "
            f"{time.strftime('%Y-%m-%d %H:%M:%S')}"
        )
        try:
            KINDS[kind].run(from_dict(KINDS[kind].config, config))
            status = {"state": DONE}
        except Exception as error:  # reported in status.json; the other trials go on
            traceback.print_exc()
            status = {"state": FAILED, "error": f"{type(error).__name__}: {error}"}
    status["seconds"] = round(time.time() - started, 1)
    write_status(folder, status)
    return status


class Runner:
    """Runs a sweep's trials that have not finished yet, as Ray tasks.

    Args:
        sweep: the sweep.
        out: its directory.
        max_parallel: trials running at once (None: as many as the cluster's slots).
    """

    def __init__(self, sweep: Sweep, out: Path, max_parallel: int | None = None):
        self.sweep, self.out, self.max_parallel = sweep, out, max_parallel
        self.trials = sweep.trials()
        self.counts = dict.fromkeys(("done", "running", "failed", "pending"), 0)
        self.failures: dict[str, str] = {}

    def prepare(self, resume: bool) -> None:
        """Writes sweep.json, or checks it against the sweep with ``resume``.

        Raises:
            SweepError: the directory holds a sweep and ``resume`` is off, or another sweep.
        """
        record = self.out / "sweep.json"
        described = {
            "sweep": self.sweep.to_dict(),
            "trials": [{"name": t.name, "point": t.point} for t in self.trials],
        }
        if record.exists():
            if not resume:
                raise SweepError(
                    f"{self.out} already holds a sweep; pass --resume or another --out"
                )
            if json.loads(record.read_text())["sweep"] != described["sweep"]:
                raise SweepError(f"{self.out} holds another sweep than this file describes")
            return
        self.out.mkdir(parents=True, exist_ok=True)
        text = json.dumps(described, indent=2)
        checkpoint.atomic_write(record, lambda f: f.write(text.encode()))

    def run(self) -> int:
        """Runs the unfinished trials; returns how many failed."""
        import ray

        to_run = []
        for trial in self.trials:
            folder = trial.folder(self.out)
            status = read_status(folder)
            if status is not None and status["state"] == DONE:
                self.counts["done"] += 1
                continue
            try:
                config = to_dict(self.sweep.config(trial, folder))
            except ConfigError as error:  # a bad axis value: this trial only
                self._failed(trial, folder, f"ConfigError: {error}")
                continue
            to_run.append((trial, config))
        self.counts["pending"] = len(to_run)
        self._progress()
        resources = self.sweep.resources
        task = ray.remote(max_retries=0, max_calls=1, **resources)(run_trial)
        limit = self.max_parallel or self._slots(ray.cluster_resources())
        running = {}
        while to_run or running:
            while to_run and len(running) < limit:
                trial, config = to_run.pop(0)
                folder = trial.folder(self.out)
                folder.mkdir(parents=True, exist_ok=True)
                (folder / "status.json").unlink(missing_ok=True)  # a failed one, tried again
                running[task.remote(self.sweep.kind, config, str(folder))] = trial
                self.counts["pending"] -= 1
                self.counts["running"] += 1
            self._progress()
            ready = []
            while not ready:  # in slices, so that a SIGTERM's handler gets to run
                ready, _ = ray.wait(list(running), num_returns=1, timeout=1.0)
            trial = running.pop(ready[0])
            self.counts["running"] -= 1
            folder = trial.folder(self.out)
            try:
                status = ray.get(ready[0])
            except ray.exceptions.RayError as error:  # the worker died (killed, out of memory)
                status = {"state": FAILED, "error": f"{type(error).__name__}: {error}"}
                write_status(folder, status)
            if status["state"] == DONE:
                self.counts["done"] += 1
            else:
                self._failed(trial, folder, status["error"], record=False)
        self._progress()
        for name, error in self.failures.items():
            print(f"sweep: trial {name} failed: {error}")
        return len(self.failures)

    def _slots(self, cluster: dict) -> int:
        slots = [
            cluster.get(resource, 0) / amount
            for resource, amount in (
                ("CPU", self.sweep.resources["num_cpus"]),
                ("GPU", self.sweep.resources["num_gpus"]),
            )
            if amount
        ]
        return max(int(min(slots, default=1)), 1)

    def _failed(self, trial: Trial, folder: Path, error: str, record: bool = True) -> None:
        if record:
            folder.mkdir(parents=True, exist_ok=True)
            write_status(folder, {"state": FAILED, "error": error})
        self.failures[trial.name] = error.splitlines()[0] if error else "unknown error"
        self.counts["failed"] += 1
        print(f"sweep: trial {trial.name} failed: {self.failures[trial.name]}")

    def _progress(self) -> None:
        c = self.counts
        print(
            f"sweep {self.sweep.name}: {c['done']}/{len(self.trials)} done, {c['running']} "
            f"running, {c['failed']} failed, {c['pending']} pending",
            flush=True,
        )


@contextlib.contextmanager
def locked(out: Path):
    """Holds the sweep directory's lock, so that two runners never run one sweep."""
    out.mkdir(parents=True, exist_ok=True)
    with (out / ".lock").open("w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(f"another sweep runner is running {out}") from None
        yield


def start_ray(address: str | None) -> None:
    """A local Ray (no dashboard) or the cluster at ``address``; Ray's logs stay in its temp
    directory, the trials' output in their folders.

    Raises:
        SweepError: the cluster at ``address`` cannot be reached.
    """
    import ray

    options = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address is None:
        # Ray runs its workers at niceness 15 by default: on a machine that does other work
        # too, the trials (the sweep's whole point) would then get what the rest leaves
        os.environ.setdefault("RAY_worker_niceness", "0")
        # "local": a Ray of its own, even where a cluster started with `ray start` runs here
        ray.init(address="local", include_dashboard=False, **options)
        return
    try:
        ray.init(address=address, **options)
    except ConnectionError as error:  # e.g. no cluster there, or its token missing
        raise SweepError(
            f"cannot reach the Ray cluster at {address} ({str(error).splitlines()[-1]}); with "
            "an explicit address and Ray's token authentication set RAY_AUTH_MODE=token"
        ) from None


def main(argv=None) -> int:
    """Entry point of ``sweep``: runs a sweep file's unfinished trials; the exit status is 0
    when all are done, 1 when some failed, 2 for a bad sweep file or directory."""
    parser = argparse.ArgumentParser(prog="sweep", description=__doc__.splitlines()[0])
    parser.add_argument("file", metavar="SWEEP.yaml", help="the sweep file")
    parser.add_argument("--address", help="a running Ray cluster (default: a local Ray)")
    parser.add_argument("--max-parallel", type=int, help="trials at once (default: all slots)")
    parser.add_argument("--resume", action="store_true", help="go on with the sweep in --out")
    parser.add_argument("--out", help="sweep directory (default: runs/sweeps/<file stem>)")
    args = parser.parse_args(argv)
    if args.max_parallel is not None and args.max_parallel < 1:
        parser.error(f"--max-parallel must be >= 1, got {args.max_parallel}")
    # a SIGTERM ends the runner as an exception would: Ray is shut down and stops the trials
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        sweep = Sweep.load(args.file)
        # absolute: the trials' workers need not share the runner's working directory
        out = Path(args.out or Path("runs") / "sweeps" / Path(args.file).stem).absolute()
        runner = Runner(sweep, out, args.max_parallel)
        with locked(out):
            runner.prepare(args.resume)
            start_ray(args.address)
            failed = runner.run()
    except SweepError as error:
        print(f"sweep: error: {error}", file=sys.stderr)
        return 2
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

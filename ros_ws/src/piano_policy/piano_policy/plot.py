"""Learning curves of training runs, as the seed paper's Fig. 3 and 4.

``plot RUN_DIR... [-o OUT.png]`` reads each run's ``config.json`` and ``metrics.csv``, groups the
runs by configuration (the saved config without the seed and the fields that do not change
learning), and draws per group the mean over seeds with a 95 % confidence band (Student t) where
a group has several runs: (a) training episode return, (b) the same over the first 100K steps,
(c) critic loss, (d) policy loss, (e) key F1 of the evaluations.
"""

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

# Config fields that name, schedule or extend a run but do not change what it learns.
NOT_CONFIGURATION = frozenset(
    {
        "seed",
        "out",
        "resume",
        "steps",
        "device",
        "threads",
        "log_interval",
        "checkpoint_interval",
        "eval_interval",
        "eval_episodes",
    }
)
PANELS = (
    ("train_episode_return", "episode return", None),
    ("train_episode_return", "episode return, first 100K steps", 100_000),
    ("critic_loss", "critic loss", None),
    ("actor_loss", "policy loss", None),
    ("key_f1", "key F1 (evaluation)", None),
)


class PlotError(ValueError):
    """Raised when a run directory lacks its config or metrics."""


@dataclass
class Run:
    """One run: its directory, saved config and metric columns (by name, over ``step``)."""

    path: Path
    config: dict
    metrics: dict[str, np.ndarray]

    @property
    def configuration(self) -> dict:
        """The flattened config without the fields in NOT_CONFIGURATION."""
        return {k: v for k, v in _flatten(self.config).items() if k not in NOT_CONFIGURATION}


def load_run(path: str | Path) -> Run:
    """Reads ``config.json`` and ``metrics.csv`` of a run directory.

    Raises:
        PlotError: either file is missing or empty.
    """
    path = Path(path)
    try:
        config = json.loads((path / "config.json").read_text())
        with (path / "metrics.csv").open(newline="") as file:
            rows = list(csv.DictReader(file))
    except (OSError, json.JSONDecodeError) as error:
        raise PlotError(f"{path} is not a run directory: {error}") from None
    if not rows:
        raise PlotError(f"{path}/metrics.csv has no rows yet")
    # an empty cell is a score with nothing to score (the pedal F1 of a piece without pedal)
    metrics = {name: np.array([float(r[name] or "nan") for r in rows]) for name in rows[0]}
    return Run(path, config, metrics)


def group_runs(runs: list[Run]) -> dict[str, list[Run]]:
    """Runs grouped by configuration, each group labelled by what sets it apart."""
    groups: dict[str, list[Run]] = {}
    for run in runs:
        groups.setdefault(json.dumps(run.configuration, sort_keys=True), []).append(run)
    configurations = [json.loads(key) for key in groups]
    varying = sorted(
        name
        for name in configurations[0]
        if any(c.get(name) != configurations[0].get(name) for c in configurations)
    )
    labelled = {}
    for key, members in groups.items():
        configuration = json.loads(key)
        label = ", ".join(f"{name}={_show(configuration.get(name))}" for name in varying)
        labelled[label or _show(configuration.get("encoder", "all runs"))] = members
    return labelled


def mean_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs (axis 0) and the 95 % t-interval around it (mean itself for one run).

    NaN entries (no value at that step) are left out of that step's statistics.
    """
    present = ~np.isnan(values)
    count = present.sum(axis=0)
    filled = np.where(present, values, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = filled.sum(axis=0) / count
        squares = np.where(present, values - mean, 0.0) ** 2
        error = np.sqrt(squares.sum(axis=0) / np.maximum(count - 1, 1) / count)
    half = np.where(count > 1, stats.t.ppf(0.975, np.maximum(count - 1, 1)) * error, 0.0)
    return mean, mean - half, mean + half


def aligned(runs: list[Run], metric: str, x: str = "step") -> tuple[np.ndarray, np.ndarray]:
    """(values of column ``x`` common to every run, the metric's values (runs, points))."""
    by_step = [dict(zip(r.metrics[x].tolist(), r.metrics[metric])) for r in runs]
    steps = sorted(set.intersection(*(set(values) for values in by_step)))
    values = np.array([[values[s] for s in steps] for values in by_step], dtype=float)
    return np.array(steps), values.reshape(len(runs), len(steps))


def plot(run_dirs: list[str], out: str) -> dict[str, list[Run]]:
    """Draws the panels for the runs into ``out``; returns the groups drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = group_runs([load_run(d) for d in run_dirs])
    figure, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.6))
    for (metric, title, max_step), axis in zip(PANELS, axes):
        for label, runs in groups.items():
            steps, values = aligned(runs, metric)
            if max_step is not None:
                keep = steps <= max_step
                steps, values = steps[keep], values[:, keep]
            if not len(steps) or np.isnan(values).all():
                continue
            mean, low, high = mean_band(values)
            line = axis.plot(steps, mean, label=f"{label} (n={len(runs)})")[0]
            if len(runs) > 1:
                axis.fill_between(steps, low, high, color=line.get_color(), alpha=0.2)
        axis.set_title(title)
        axis.set_xlabel("environment steps")
        axis.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize="small")
    figure.tight_layout(rect=(0, 0.06 + 0.04 * math.ceil(len(labels) / 3), 1, 1))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=120)
    plt.close(figure)
    return groups


def main(argv=None) -> int:
    """Entry point of ``plot``."""
    parser = argparse.ArgumentParser(prog="plot", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR", help="training run directories")
    parser.add_argument("-o", "--output", default="curves.png", help="image to write")
    args = parser.parse_args(argv)
    try:
        groups = plot(args.runs, args.output)
    except PlotError as error:
        print(f"plot: error: {error}", file=sys.stderr)
        return 2
    for label, runs in groups.items():
        print(f"{label}: {len(runs)} run(s)")
    print(f"wrote {args.output}")
    return 0


def _flatten(config: dict) -> dict:
    flat = {}
    for key, value in config.items():
        if isinstance(value, dict):
            flat.update(_flatten(value))
        else:
            flat[key] = value
    return flat


def _show(value) -> str:
    if isinstance(value, list):
        return "x".join(str(v) for v in value)
    if isinstance(value, float) and math.isfinite(value):
        return f"{value:g}"
    return str(value)


if __name__ == "__main__":
    sys.exit(main())

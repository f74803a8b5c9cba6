"""The statistics of a sweep, ``report SWEEP_DIR [--reps N]``, with rliable.

Trials are grouped into configurations by their axes' values without the seed. For each
configuration and each evaluation step common to its finished trials, the interquartile mean
(IQM) over seeds and its stratified-bootstrap 95 % interval (``rliable.library.
get_interval_estimates``, percentile method); at the last evaluation step the same for the final
scores; and the probability of improvement (``rliable.metrics.probability_of_improvement``, with
its interval) between the configurations that differ in one axis. Writes into SWEEP_DIR:

- ``report.md``: the final scores (key F1 with its precision and recall) and the probabilities
  of improvement, as Markdown tables;
- ``intervals.csv``: configuration, metric, step, IQM, low, high, seeds (every curve point);
- ``curves.png``: the IQM with its 95 % band of each panel: for train trials the seed paper's
  (training episode return, critic loss, policy loss, key F1 of the evaluations) against
  steps; for distill trials key F1, precision, recall and the regression loss against the
  teacher labels used (one point per DAgger round). ``MEASURES`` names them.
"""

import argparse
import contextlib
import csv
import itertools
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from piano_policy.plot import PlotError, aligned, load_run
from piano_policy.sweep import DONE, read_status

SEED_AXES = frozenset({"seed"})


@dataclass(frozen=True)
class Measures:
    """What the trials of one kind are reported by."""

    x: str
    """the metrics.csv column the curves run along"""
    x_label: str
    panels: tuple[tuple[str, str], ...]
    """(metrics.csv column, panel title) of each curve panel"""
    final: tuple[tuple[str, str], ...]
    """(score, column) of a trial's final scores; "column:mean" is its mean over evaluations
    (the area under its curve, a measure of how fast it rose), "column:max" its best"""
    improvement: tuple[str, ...]
    """the final scores compared by probability of improvement"""
    log_scale: frozenset[str] = frozenset()
    """the panels (metrics.csv columns) drawn on a log y axis"""


MEASURES = {
    "train": Measures(  # the panels are the seed paper's Fig. 3 (a, c, d) and Fig. 4
        x="step",
        x_label="environment steps",
        panels=(
            ("train_episode_return", "episode return (training)"),
            ("critic_loss", "critic loss (log scale)"),
            ("actor_loss", "policy loss"),
            ("key_f1", "key F1 (evaluation)"),
        ),
        final=(
            ("eval return", "eval_episode_return"),
            ("mean eval return over evaluations", "eval_episode_return:mean"),
            ("key F1", "key_f1"),
            ("key precision", "key_precision"),
            ("key recall", "key_recall"),
            ("critic loss", "critic_loss"),
            ("policy loss", "actor_loss"),
        ),
        improvement=("key F1", "eval return", "mean eval return over evaluations"),
        # it falls by three orders of magnitude in the first updates, which would flatten the
        # rest of its curve on a linear axis
        log_scale=frozenset({"critic_loss"}),
    ),
    "distill": Measures(  # one evaluation per DAgger round, after its training
        x="labels",
        x_label="teacher labels (one point per DAgger round)",
        panels=(
            ("key_f1", "key F1 (student, deterministic)"),
            ("key_precision", "key precision"),
            ("key_recall", "key recall"),
            ("loss", "regression loss"),
        ),
        final=(
            ("key F1", "key_f1"),
            ("key precision", "key_precision"),
            ("key recall", "key_recall"),
            ("best key F1 over rounds", "key_f1:max"),
            ("mean key F1 over rounds", "key_f1:mean"),
        ),
        improvement=("key F1", "best key F1 over rounds", "mean key F1 over rounds"),
    ),
}
MEASURES["refine"] = MEASURES["train"]  # refine trials are train runs from a given actor
CONFIDENCE = 0.95
FEW_SEEDS = 3  # below it, report.md says that the intervals say little


class ReportError(ValueError):
    """Raised when a directory is not a sweep or has no finished trial."""


@dataclass
class Configuration:
    """The finished trials of one point of the grid without its seed."""

    label: str
    point: dict
    runs: list


def iqm(scores: np.ndarray) -> np.ndarray:
    """The IQM over runs (axis 0) of each column: rliable's ``aggregate_iqm`` per column."""
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(scores[:, [j]]) for j in range(scores.shape[1])])


@contextlib.contextmanager
def seeded(seed: int):
    """numpy's global generator seeded with ``seed``, restored afterwards: rliable's stratified
    bootstraps draw their resamples from it (not from their random_state)."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def intervals(scores: dict[str, np.ndarray], reps: int, seed: int) -> dict[str, np.ndarray]:
    """Per key, the IQM of each column of its (runs, columns) scores and the bootstrap interval:
    an array (3, columns) of IQM, low, high. Runs are resampled within each column (rliable's
    stratified bootstrap, a column a task), so each column's interval is that column's own."""
    from rliable import library

    with seeded(seed):
        point, interval = library.get_interval_estimates(
            scores, iqm, reps=reps, confidence_interval_size=CONFIDENCE
        )
    return {key: np.vstack([point[key], interval[key]]) for key in scores}


def improvement(pairs: dict[str, tuple], reps: int, seed: int) -> dict[str, np.ndarray]:
    """Per key, P(X > Y) of its (scores X, scores Y) and the bootstrap interval (low, high)."""
    from rliable import library, metrics

    def probability(x, y):
        return np.array([metrics.probability_of_improvement(x, y)])

    with seeded(seed):
        point, interval = library.get_interval_estimates(
            {key: list(pair) for key, pair in pairs.items()},
            probability,
            reps=reps,
            confidence_interval_size=CONFIDENCE,
        )
    return {key: np.concatenate([point[key], interval[key][:, 0]]) for key in pairs}


def load_sweep(sweep_dir: Path) -> tuple[list[Configuration], list[str], Measures]:
    """The configurations of a sweep's finished trials, a line per trial left out, and what
    its kind of trial is reported by.

    Raises:
        ReportError: not a sweep directory, or no trial has finished.
    """
    try:
        described = json.loads((sweep_dir / "sweep.json").read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ReportError(f"{sweep_dir} is not a sweep directory: {error}") from None
    configurations: dict[str, Configuration] = {}
    left_out = []
    for trial in described["trials"]:
        folder = sweep_dir / "trials" / trial["name"]
        status = read_status(folder)
        if status is None or status["state"] != DONE:
            state = "not finished" if status is None else f"{status['state']}: {status['error']}"
            left_out.append(f"{trial['name']} ({state})")
            continue
        try:
            run = load_run(folder)
        except PlotError as error:
            left_out.append(f"{trial['name']} ({error})")
            continue
        # a seed axis by its dotted path too (a distill trial's is distill.seed)
        point = {k: v for k, v in trial["point"].items() if k.split(".")[-1] not in SEED_AXES}
        label = ", ".join(f"{k.split('.')[-1]}={_show(v)}" for k, v in point.items()) or "all"
        configurations.setdefault(label, Configuration(label, point, [])).runs.append(run)
    if not configurations:
        raise ReportError(f"{sweep_dir}: no trial has finished")
    return list(configurations.values()), left_out, MEASURES[described["sweep"]["kind"]]


def curve_intervals(configurations, metric: str, reps: int, seed: int, x: str = "step") -> dict:
    """Per configuration label: (x values, (3, points) IQM/low/high) of one metric, at the
    values of column ``x`` where each of its runs has one."""
    steps, scores = {}, {}
    for c in configurations:
        at, values = aligned(c.runs, metric, x)
        keep = ~np.isnan(values).any(axis=0)
        if keep.any():
            steps[c.label], scores[c.label] = at[keep], values[:, keep]
    estimates = intervals(scores, reps, seed) if scores else {}
    return {label: (steps[label], estimates[label]) for label in scores}


def final_scores(configuration: Configuration, final: tuple) -> np.ndarray:
    """(runs, scores) of each run's ``final`` scores (``Measures.final``)."""
    reductions = {"mean": np.nanmean, "max": np.nanmax, "": lambda values: values[-1]}
    rows = []
    for run in configuration.runs:
        row = []
        for _, column in final:
            name, _, reduce = column.partition(":")
            row.append(float(reductions[reduce](run.metrics[name])))
        rows.append(row)
    return np.array(rows)


def differing_in_one_axis(configurations) -> list[tuple]:
    """The pairs (X, Y) of configurations whose points differ in exactly one axis."""
    pairs = []
    for x, y in itertools.combinations(configurations, 2):
        if sum(x.point[k] != y.point[k] for k in x.point) == 1:
            pairs.append((x, y))
    return pairs


def report(sweep_dir: str | Path, reps: int = 2000, seed: int = 0) -> dict:
    """Writes report.md, intervals.csv and curves.png into the sweep directory; returns the
    numbers written (curves, final, improvement, left_out)."""
    sweep_dir = Path(sweep_dir)
    configurations, left_out, measures = load_sweep(sweep_dir)
    curves = {
        metric: curve_intervals(configurations, metric, reps, seed, measures.x)
        for metric, _ in measures.panels
    }
    finals = {c.label: final_scores(c, measures.final) for c in configurations}
    complete = {k: v[:, ~np.isnan(v).any(axis=0)] for k, v in finals.items()}
    final = {}
    for label, estimate in intervals(complete, reps, seed).items():
        known = ~np.isnan(finals[label]).any(axis=0)
        final[label] = np.full((3, len(measures.final)), math.nan)
        final[label][:, known] = estimate
    pairs = {}
    for x, y in differing_in_one_axis(configurations):
        for score in measures.improvement:
            j = [name for name, _ in measures.final].index(score)
            xs, ys = finals[x.label][:, [j]], finals[y.label][:, [j]]
            if not (np.isnan(xs).any() or np.isnan(ys).any()):
                pairs[f"{x.label} > {y.label} | {score}"] = (xs, ys)
    probabilities = improvement(pairs, reps, seed) if pairs else {}
    _write_intervals(sweep_dir / "intervals.csv", configurations, curves, final, measures)
    _plot(sweep_dir / "curves.png", configurations, curves, measures)
    _write_markdown(sweep_dir, configurations, final, probabilities, left_out, reps, measures)
    return {"curves": curves, "final": final, "improvement": probabilities, "left_out": left_out}


def _write_intervals(path: Path, configurations, curves, final, measures: Measures) -> None:
    seeds = {c.label: len(c.runs) for c in configurations}
    with path.open("w", newline="") as file:
        out = csv.writer(file)
        out.writerow(("configuration", "metric", measures.x, "iqm", "low", "high", "seeds"))
        for metric, by_label in curves.items():
            for label, (steps, estimate) in by_label.items():
                for i, step in enumerate(steps):
                    out.writerow((label, metric, int(step), *estimate[:, i], seeds[label]))
        for label, estimate in final.items():
            for j, (score, _) in enumerate(measures.final):
                out.writerow((label, f"final {score}", "last", *estimate[:, j], seeds[label]))


def _plot(path: Path, configurations, curves, measures: Measures) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = measures.panels
    figure, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8))
    for (metric, title), axis in zip(panels, axes):
        for c in configurations:
            if c.label not in curves[metric]:
                continue
            steps, (mean, low, high) = curves[metric][c.label]
            line = axis.plot(steps, mean, label=f"{c.label} (n={len(c.runs)})")[0]
            axis.fill_between(steps, low, high, color=line.get_color(), alpha=0.2)
        axis.set_title(title)
        axis.set_xlabel(measures.x_label)
        if metric in measures.log_scale:
            axis.set_yscale("log")
        axis.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    for axis in axes[1:]:  # a panel the first lacks (no training return yet) still has a legend
        if not handles:
            handles, labels = axis.get_legend_handles_labels()
    rows = math.ceil(len(labels) / 3)
    figure.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize="small")
    figure.suptitle("IQM over seeds, 95 % stratified-bootstrap band (rliable)", fontsize="medium")
    figure.tight_layout(rect=(0, 0.05 + 0.05 * rows, 1, 1))
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _cell(estimate: np.ndarray, j: int) -> str:
    value, low, high = estimate[:, j]
    if math.isnan(value):
        return "n/a"
    return f"{value:.3g} [{low:.3g}, {high:.3g}]"


def _write_markdown(
    sweep_dir: Path, configurations, final, probabilities, left_out, reps, measures: Measures
):
    name = json.loads((sweep_dir / "sweep.json").read_text())["sweep"]["name"]
    lines = [
        f"# Sweep report: {name}",
        "",
        f"Made by `report {sweep_dir}`. IQM over seeds with its stratified-bootstrap "
        f"{CONFIDENCE:.0%} interval (rliable, {reps} resamples), at each trial's last "
        "evaluation. Curves: `curves.png`; every curve point: `intervals.csv`.",
        "",
        "| configuration | seeds | " + " | ".join(name for name, _ in measures.final) + " |",
        "| --- | --- |" + " --- |" * len(measures.final),
    ]
    for c in configurations:
        cells = [_cell(final[c.label], j) for j in range(len(measures.final))]
        lines.append(f"| {c.label} | {len(c.runs)} | " + " | ".join(cells) + " |")
    if probabilities:
        lines += [
            "",
            "Probability of improvement P(X > Y) between configurations that differ in one "
            "axis (rliable; 0.5: no difference; an interval that excludes 0.5 is a "
            "difference at this confidence).",
            "",
            "| X | Y | score | P(X > Y) [95 % interval] |",
            "| --- | --- | --- | --- |",
        ]
        for key, (p, low, high) in probabilities.items():
            pair, score = key.split(" | ")
            x, y = pair.split(" > ")
            lines.append(f"| {x} | {y} | {score} | {p:.2f} [{low:.2f}, {high:.2f}] |")
    few = [c.label for c in configurations if len(c.runs) < FEW_SEEDS]
    if few:
        lines += [
            "",
            f"Fewer than {FEW_SEEDS} seeds in {'; '.join(few)}: a bootstrap resamples only the "
            "seeds there are, so an interval spans at most their range, and P(X > Y) collapses "
            "to [0, 0] or [1, 1] whenever every run of one beats every run of the other. These "
            "intervals say little.",
        ]
    if left_out:
        lines += ["", "Trials left out: " + "; ".join(left_out) + "."]
    (sweep_dir / "report.md").write_text("\n".join(lines) + "\n")


def _show(value) -> str:
    if isinstance(value, list):
        return "x".join(map(str, value))
    return f"{value:g}" if isinstance(value, float) else str(value)


def main(argv=None) -> int:
    """Entry point of ``report``."""
    parser = argparse.ArgumentParser(prog="report", description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", metavar="SWEEP_DIR", help="the sweep's directory")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    args = parser.parse_args(argv)
    try:
        result = report(args.sweep_dir, args.reps, args.seed)
    except ReportError as error:
        print(f"report: error: {error}", file=sys.stderr)
        return 2
    for line in result["left_out"]:
        print(f"report: left out {line}")
    print(f"wrote {Path(args.sweep_dir) / 'report.md'}, intervals.csv and curves.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

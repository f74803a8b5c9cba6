"""Figures of an evaluated episode: goal against played piano roll, and F1 over time.

Drawn with matplotlib's object API on the Agg canvas, so no GUI backend or global state.
"""

import numpy as np
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from piano_score.trajectory import LOWEST_MIDI_PITCH, NUM_KEYS

# The cells of the roll: what the score asked for against what was played.
SILENT, CORRECT, WRONG, MISSED = range(4)
CELL_COLOURS = {
    SILENT: "#ffffff",
    CORRECT: "#2ca02c",  # asked for and played
    WRONG: "#d62728",  # played, not asked for
    MISSED: "#1f77b4",  # asked for, not played
}
CELL_LABELS = {CORRECT: "correct", WRONG: "wrong (played, not in the goal)", MISSED: "missed"}
_MARGIN_KEYS = 2
SUSTAIN_NOT_APPLICABLE = "sustain F1 n/a (no pedal in the goal)"


def roll_cells(goal, played) -> np.ndarray:
    """Per frame and key (or pedal): SILENT, CORRECT, WRONG or MISSED.

    Args:
        goal: (T, K) bool, what the score asks for.
        played: (T, K) bool, what was played.
    """
    goal, played = np.asarray(goal, dtype=bool), np.asarray(played, dtype=bool)
    cells = np.full(goal.shape, SILENT, dtype=np.int8)
    cells[goal & played] = CORRECT
    cells[~goal & played] = WRONG
    cells[goal & ~played] = MISSED
    return cells


def save_piano_roll(path, goal_frames, played_frames, control_timestep: float, title: str = ""):
    """Writes the goal-against-played piano roll (keys above, sustain pedal below) as a PNG.

    Args:
        path: the PNG to write.
        goal_frames: (T, 89) bool, the goal keys then the pedal per step.
        played_frames: (T, 89) bool, the played keys then the pedal per step.
        control_timestep: seconds per step.
        title: the figure's title.
    """
    cells = roll_cells(goal_frames, played_frames)
    keys, pedal = cells[:, :NUM_KEYS].T, cells[:, NUM_KEYS:].T
    used = np.flatnonzero((keys != SILENT).any(axis=1))
    low = max(0, (used.min() if used.size else 39) - _MARGIN_KEYS)  # 39: middle C
    high = min(NUM_KEYS - 1, (used.max() if used.size else 39) + _MARGIN_KEYS)
    seconds = len(cells) * control_timestep
    figure = Figure(figsize=(12, 6), layout="constrained")
    roll, pedal_axes = figure.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [8, 1]})
    image_options = dict(aspect="auto", origin="lower", interpolation="nearest")
    roll.imshow(
        _rgb(keys[low : high + 1]),
        extent=(0, seconds, LOWEST_MIDI_PITCH + low - 0.5, LOWEST_MIDI_PITCH + high + 0.5),
        **image_options,
    )
    roll.set_ylabel("MIDI pitch")
    roll.set_title(title or "goal against played")
    roll.yaxis.set_major_locator(MaxNLocator(integer=True))
    figure.legend(
        handles=[Patch(color=CELL_COLOURS[c], label=label) for c, label in CELL_LABELS.items()],
        loc="outside upper right",
        ncols=len(CELL_LABELS),
        fontsize="small",
    )
    pedal_axes.imshow(_rgb(pedal), extent=(0, seconds, 0, 1), **image_options)
    pedal_axes.set_yticks([])
    pedal_axes.set_ylabel("pedal")
    pedal_axes.set_xlabel("seconds")
    figure.savefig(path, dpi=100)


def save_f1_curve(path, step_key_f1, step_sustain_f1, control_timestep: float, title: str = ""):
    """Writes F1 over time as a PNG: each step's key F1 and the running means of key and pedal.

    Args:
        path: the PNG to write.
        step_key_f1: (T,) the key F1 of each step.
        step_sustain_f1: (T,) the sustain F1 of each step, or None where the pedal is not
            applicable (the legend says "sustain F1 n/a").
        control_timestep: seconds per step.
        title: the figure's title.
    """
    step_key_f1 = np.asarray(step_key_f1, dtype=float)
    seconds = np.arange(len(step_key_f1)) * control_timestep
    frames = np.arange(1, len(step_key_f1) + 1)
    figure = Figure(figsize=(12, 4), layout="constrained")
    axes = figure.subplots()
    axes.step(
        seconds, step_key_f1, where="post", color="0.7", linewidth=0.8, label="key F1 of the step"
    )
    axes.plot(seconds, np.cumsum(step_key_f1) / frames, color="C0", label="key F1 (running mean)")
    if step_sustain_f1 is None:
        axes.plot([], [], " ", label=SUSTAIN_NOT_APPLICABLE)  # a legend line, no curve
    else:
        axes.plot(
            seconds,
            np.cumsum(np.asarray(step_sustain_f1, dtype=float)) / frames,
            color="C1",
            label="sustain F1 (running mean)",
        )
    axes.set_ylim(-0.02, 1.02)
    axes.set_xlabel("seconds")
    axes.set_ylabel("F1")
    axes.set_title(title or "F1 over time")
    axes.legend(loc="lower right", fontsize="small")
    figure.savefig(path, dpi=100)


def _rgb(cells: np.ndarray) -> np.ndarray:
    palette = np.array([to_rgb(CELL_COLOURS[c]) for c in sorted(CELL_COLOURS)])
    return palette[cells]

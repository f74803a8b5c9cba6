"""inspect: what a piece holds, and its piano roll as a PNG.

    inspect fur_elise [--png roll.png] [--fingering annotated|planned|none]

Prints the duration, the notes per hand, the polyphony, the range, the pedal, where the
fingering comes from and the notes no fingering can reach; with --png, writes the trajectory's
piano roll (keys coloured by finger, the pedal below) there. Without it, no file is written.
"""

import argparse
from pathlib import Path

import numpy as np

from piano_score import cli
from piano_score.notes import LEFT, RIGHT, pitch_name
from piano_score.score import FINGERING_MODES, Fingering, Score
from piano_score.trajectory import LOWEST_MIDI_PITCH, NUM_FINGERS, NoteTrajectory


def report(score: Score, fingering: Fingering, trajectory: NoteTrajectory) -> list[str]:
    """The lines inspect prints."""
    low, high = score.pitch_range
    hands = [n.hand for n in fingering.score.notes]
    frames = len(trajectory)
    lines = [
        f"piece        {score.name}",
        f"duration     {score.duration:.3f} s, {frames} frames of {trajectory.control_timestep} s",
        f"notes        {len(score.notes)} (right {hands.count(RIGHT)}, left {hands.count(LEFT)},"
        f" no hand {hands.count(None)})",
        f"polyphony    {score.max_polyphony()} notes at once, "
        f"{int(trajectory.keys.sum(axis=1).max())} keys in one frame",
        f"range        {pitch_name(low)} ({low}) to {pitch_name(high)} ({high})",
        f"pedal        {len(score.sustain)} events, down in {trajectory.sustain.sum()} frames",
        f"fingering    {fingering.source}",
    ]
    if score.num_dropped:
        lines.append(f"dropped      {score.num_dropped} notes outside A0-C8")
    lines.append(f"unreachable  {len(fingering.unreachable) or 'none'}")
    lines += [
        f"  {u.note.name} at {u.note.onset:.3f} s ({u.note.hand} hand): {u.reason}"
        for u in fingering.unreachable
    ]
    return lines


def plot_piano_roll(trajectory: NoteTrajectory, path: Path) -> None:
    """Keys over time coloured by finger (grey without one), with the pedal in a strip below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    keys = trajectory.keys.T.astype(float)
    fingers = trajectory.key_fingers
    image = np.where(keys > 0, NUM_FINGERS, np.nan)  # NUM_FINGERS: a key without a finger
    if fingers is not None:
        image = np.where((keys > 0) & (fingers.T >= 0), fingers.T, image)
    colours = ListedColormap(
        [plt.get_cmap("tab10")(i) for i in range(NUM_FINGERS)] + [(0.45, 0.45, 0.45, 1.0)]
    )
    seconds = len(trajectory) * trajectory.control_timestep
    figure, (roll, pedal) = plt.subplots(
        2, 1, sharex=True, figsize=(12, 6), gridspec_kw={"height_ratios": [8, 1]}
    )
    extent = (0, seconds, LOWEST_MIDI_PITCH - 0.5, LOWEST_MIDI_PITCH + keys.shape[0] - 0.5)
    roll.imshow(
        image, aspect="auto", origin="lower", cmap=colours, vmin=-0.5, vmax=NUM_FINGERS + 0.5,
        interpolation="nearest", extent=extent,
    )  # fmt: skip
    roll.set_ylabel("MIDI pitch")
    roll.set_title(f"{trajectory.name}: colour = finger (0-4 right, 5-9 left), grey = none")
    pedal.imshow(
        trajectory.sustain[None, :].astype(float), aspect="auto", cmap="Greys", vmin=0, vmax=1,
        interpolation="nearest", extent=(0, seconds, 0, 1),
    )  # fmt: skip
    pedal.set_yticks([])
    pedal.set_ylabel("pedal")
    pedal.set_xlabel("seconds")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main(argv=None) -> int:
    """Entry point of `inspect`."""
    parser = argparse.ArgumentParser(prog="inspect", description=__doc__.splitlines()[0])
    cli.add_piece_arguments(parser)
    parser.add_argument("--png", type=Path, help="write the piano roll to this PNG")
    parser.add_argument("--fingering", choices=FINGERING_MODES, default="annotated")
    parser.add_argument("--control-timestep", type=float, default=0.05, help="seconds per frame")
    args = parser.parse_args(argv)

    def body():
        score = cli.load_piece(args)
        fingering = score.with_fingering(args.fingering)
        trajectory = score.trajectory(args.control_timestep, args.fingering)
        print("\n".join(report(score, fingering, trajectory)))
        if args.png:
            plot_piano_roll(trajectory, args.png)
            print(f"piano roll   {args.png}")

    return cli.run("inspect", body)


if __name__ == "__main__":
    raise SystemExit(main())

"""One performance of a piece through the ROS graph, recorded, scored and reported.

Starts the graph of piano_graph's performance.launch.yaml (the recorder, the evaluator, the
score, the player and the sim in lockstep for one episode), the recorder first. The player is a
trained network by default: --checkpoint C, else the piece's own shipped player, else the
shipped generalist (``piano_policy.shipped``), else, where none ships, the IK expert, which
says so; --policy expert plays the expert. It stops it cleanly once the
evaluator has written its report; then evaluates the bag offline for the plots and the WAV.
A node that is not built stops it before anything starts: no other player stands in.
`--replay BAG` plays a recording into a fresh evaluator instead. Run it through ./scripts/play,
which sets up and activates the workspace first.
"""

import argparse
import json
import os
import subprocess
import sys
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def launch(name, cmd, out):
    """One process of the graph, its output in OUT/NAME.log."""
    from piano_graph.processes import LoggedProcess

    return LoggedProcess(cmd, out / f"{name}.log", name=name)


def ros_args(params):
    args = ["--ros-args"]
    for name, value in params.items():
        args += ["-p", f"{name}:={value}"]
    return args


def choose_checkpoint(args) -> str | None:
    """The checkpoint the network plays ("" for a fresh one), or None for the expert."""
    if args.policy == "expert" or args.search:  # the search is the expert's
        return None
    if args.checkpoint:
        return "" if args.checkpoint == "fresh" else args.checkpoint
    from piano_policy import shipped

    found = shipped.player_for(args.piece)
    if found is None:
        print(f"[play] no trained network ships for '{args.piece}': the expert plays")
    return None if found is None else str(found)


def perform(args, out):
    """Run the graph of the performance launch file for one episode; returns the bag's and
    the live report's paths."""
    from piano_graph.performance import perform

    checkpoint = choose_checkpoint(args)
    arguments = {
        "piece": args.piece,
        "player": "expert" if checkpoint is None else "network",
        "checkpoint": checkpoint or "",
        "seed": str(args.seed),
        "search": str(args.search).lower(),
    }
    return perform(arguments, out, args.timeout, announce=lambda line: print(f"[play] {line}"))


def replay(args, out):
    """Play a recorded bag into a fresh evaluator; returns its report's path."""
    from piano_eval.offline import Topics
    from piano_graph.performance import wait_for

    report = out / "report.json"
    evaluator = launch(
        "evaluator",
        ["ros2", "run", "piano_eval", "evaluator_node", *ros_args({"report_path": report})],
        out,
    )
    try:
        wait_for(lambda: "evaluating" in evaluator.output, [evaluator], 30, "evaluator")
        # Only what the evaluator reads, once it listens to all of it: a late subscription
        # would miss the first messages.
        topics = list(Topics.under().types())
        player = ["ros2", "run", "piano_eval", "play", str(args.replay),
                  "--wait-for-subscribers", "30", "--topics", *topics]  # fmt: skip
        playback = launch("player", player, out)
        wait_for(report.exists, [evaluator], args.timeout, "report from the evaluator")
        playback.stop()
    finally:
        evaluator.stop()
    return args.replay, report


def main(argv=None):
    parser = argparse.ArgumentParser(prog="play", description=__doc__.splitlines()[0])
    parser.add_argument("--piece", default="fur_elise", help="repertoire name or MIDI path")
    parser.add_argument(
        "--checkpoint", help="the policy checkpoint (.pt) to play; 'fresh': an untrained network"
    )
    parser.add_argument(
        "--policy", choices=["network", "expert"], default="network",
        help="who plays: a trained network (default: --checkpoint, else the piece's shipped "
        "player or the generalist, else the expert) or the IK expert",
    )  # fmt: skip
    parser.add_argument(
        "--search", action="store_true",
        help="the expert searches its forearm commands through a copy of the simulation "
        "(better, about 50 times slower)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="output directory (default: runs/PIECE-TIME)")
    parser.add_argument("--replay", type=Path, help="replay a recorded bag into a fresh evaluator")
    parser.add_argument("--no-audio", action="store_true", help="skip the WAV")
    parser.add_argument(
        "--timeout", type=float, help="seconds before giving up (600; 3600 with --search)"
    )
    args = parser.parse_args(argv)
    if args.timeout is None:
        args.timeout = 3600.0 if args.search else 600.0
    name = args.replay.name if args.replay else Path(args.piece).stem
    out = args.out or ROOT / "runs" / f"{name}-{datetime.now():%Y%m%d-%H%M%S}"
    out.mkdir(parents=True, exist_ok=True)
    print(f"[play] ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}, output in {out}")
    from piano_graph.performance import PerformanceError

    try:
        bag, report = (replay if args.replay else perform)(args, out)
    except PerformanceError as error:
        print(f"[play] no performance took place: {error}")
        return 1
    from piano_eval.evaluation import score_text

    summary = json.loads(report.read_text())
    print(
        f"[play] {summary['piece']}: key F1 {summary['key_f1']:.3f} "
        f"(P {summary['key_precision']:.3f}, R {summary['key_recall']:.3f}), "
        f"sustain F1 {score_text(summary['sustain_f1'])}, {summary['steps']} steps, "
        f"{summary['wrong_notes']} wrong / {summary['missed_notes']} missed notes"
    )
    for log, mark in (("expert_node", "expert planned"), ("policy_node", "playing")):
        path = out / f"{log}.log"  # who played: the expert's plan, or the network's checkpoint
        lines = path.read_text().splitlines() if path.exists() else []
        for line in [line for line in lines if mark in line][:1]:
            print(f"[play] player: {log}: {line[line.index(mark) :]}")
    print(f"[play] bag:    {bag}\n[play] report: {report}")
    if not args.replay:
        evaluation = out / "evaluation"
        command = ["ros2", "run", "piano_eval", "evaluate", str(bag), "-o", str(evaluation)]
        done = subprocess.run(command + (["--no-audio"] if args.no_audio else []),
                              capture_output=True, text=True)  # fmt: skip
        if done.returncode not in (0, 2):
            print(f"[play] offline evaluation failed:\n{done.stdout}{done.stderr}")
            return 1
        for path in sorted(evaluation.glob("*")):
            if path.suffix in (".png", ".wav"):
                print(f"[play] {path.suffix[1:]}:    {path}")
        for line in (done.stdout + done.stderr).splitlines():
            if "fluidsynth" in line or "soundfont" in line:
                print(f"[play] {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

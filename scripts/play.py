"""One performance of a piece through the ROS graph, recorded, scored and reported.

Starts the recorder, the evaluator, the score, the player (the IK expert, or a policy network
with --checkpoint) and the sim in lockstep for one episode; stops them cleanly once the
evaluator has written its report; then evaluates the bag offline for the plots and the WAV.
`--replay BAG` plays a recording into a fresh evaluator instead. Run it through ./scripts/play,
which sets up and activates the workspace first.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def executables():
    """{(package, executable)} as `ros2 pkg executables` lists them."""
    out = subprocess.run(["ros2", "pkg", "executables"], capture_output=True, text=True).stdout
    return {tuple(line.split()) for line in out.splitlines() if len(line.split()) == 2}


def launch(name, cmd, out):
    """One process of the graph, its output in OUT/NAME.log."""
    from piano_eval.processes import LoggedProcess

    return LoggedProcess(cmd, out / f"{name}.log", name=name)


def ros_args(params):
    args = ["--ros-args"]
    for name, value in params.items():
        args += ["-p", f"{name}:={value}"]
    return args


def player(args, available):
    """(package, executable, parameters) of who plays, and a note when it is not the asked one."""
    if args.checkpoint:
        return ("piano_policy", "policy_node", {"checkpoint": args.checkpoint}), None
    if args.policy == "network":
        return ("piano_policy", "policy_node", {"seed": args.seed}), None
    if ("piano_policy", "expert_node") in available:
        parameters = {"piece": args.piece, "forearm_search": str(args.search).lower()}
        return ("piano_policy", "expert_node", parameters), None
    note = "the expert is not built yet: a freshly initialised network plays instead"
    return ("piano_policy", "policy_node", {"seed": args.seed}), note


def wait_for(condition, processes, timeout, what):
    """Wait until `condition()`; fail naming `what` if a process dies or time runs out."""
    deadline = time.monotonic() + timeout
    while not condition():
        dead = [p for p in processes if not p.running()]
        if dead:
            raise RuntimeError("; ".join(f"{p.name} exited: {p.last_line()}" for p in dead))
        if time.monotonic() > deadline:
            raise RuntimeError(f"no {what} after {timeout:.0f} s")
        time.sleep(0.1)


def perform(args, out, available):
    """Run the graph for one episode; returns the live report's path."""
    (package, executable, params), note = player(args, available)
    if note:
        print(f"[play] {note}")
    bag = out / "bag"
    report = out / "report.json"
    metadata = {"piece": args.piece, "seed": args.seed, "player": executable}
    if args.checkpoint:
        metadata["checkpoint"] = args.checkpoint
    record_args = ["-o", str(bag)]
    for key, value in metadata.items():
        record_args += ["--metadata", f"{key}={value}"]
    graph = [
        ("recorder", "piano_eval", "record", record_args),
        ("evaluator", "piano_eval", "evaluator_node", ros_args({"report_path": report})),
        ("score", "piano_score", "score_node", ros_args({"piece": args.piece})),
        ("player", package, executable, ros_args(params)),
        # the sim starts once the score, the player, the evaluator and the recorder listen
        (
            "sim",
            "piano_sim",
            "sim_node",
            ros_args({"seed": args.seed, "max_episodes": 1, "wait_for_subscribers": 4}),
        ),
    ]
    missing = [f"{pkg} {exe}" for _, pkg, exe, _ in graph if (pkg, exe) not in available]
    if missing:
        raise RuntimeError("not built, so this graph cannot perform: " + ", ".join(missing))
    launched = []
    try:
        for name, pkg, exe, node_args in graph:
            print(f"[play] {name}: ros2 run {pkg} {exe}")
            launched.append(launch(name, ["ros2", "run", pkg, exe, *node_args], out))
            if name == "recorder":  # record from the first message on
                wait_for(lambda: "recording" in launched[0].output or bag.exists(),
                         launched, 30, "recorder")  # fmt: skip
        wait_for(report.exists, launched, args.timeout, "report from the evaluator")
    except RuntimeError as error:
        logs = ", ".join(str(p.log_path) for p in launched)
        raise RuntimeError(f"{error} (logs: {logs})") from None
    finally:
        for process in reversed(launched):
            process.stop()
    return bag, report


def replay(args, out, available):
    """Play a recorded bag into a fresh evaluator; returns its report's path."""
    from piano_eval.offline import Topics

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
    parser.add_argument("--checkpoint", help="a policy checkpoint (.pt) to play")
    parser.add_argument(
        "--policy", choices=["expert", "network"],
        help="who plays without a checkpoint: the IK expert (default) or a fresh network",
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
    available = executables()
    try:
        bag, report = (replay if args.replay else perform)(args, out, available)
    except RuntimeError as error:
        print(f"[play] no performance: {error}")
        return 1
    summary = json.loads(report.read_text())
    print(
        f"[play] {summary['piece']}: key F1 {summary['key_f1']:.3f} "
        f"(P {summary['key_precision']:.3f}, R {summary['key_recall']:.3f}), "
        f"sustain F1 {summary['sustain_f1']:.3f}, {summary['steps']} steps, "
        f"{summary['wrong_notes']} wrong / {summary['missed_notes']} missed notes"
    )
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

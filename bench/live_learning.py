"""Live learning over DDS: N graphs feed one learner for a fixed time; what reached the replay.

One learner_node (``-p graphs:=[/g0,...]``, its updates in its worker thread) and the graphs of
``training.launch.yaml`` (``learner:=false``: a sim, a score and a policy node following the
learner's checkpoints in each of /g0 ... /gN-1) run for ``--seconds``; then the graphs stop,
then the learner, which logs each graph's counters at exit (the episodes in progress flushed).
The figures come from that line: steps_played (the steps the graphs published, as the learner
knows them from rewards and END events), transitions_stored, transitions_lost (played but not
stored), updates; updates_per_step is updates / steps_played, and updates_per_step_past_warmup
updates / (stored − warmup), the ratio ``--samples-per-insert`` holds. The learner's resident
memory (its process tree) is read once the graphs start, every ``--memory-interval`` seconds
(``learner_rss_mb_series``) and at the end; a small ``--replay-capacity`` fills the replay
within the run, so the series shows whether memory stays flat once it is full.

    python bench/live_learning.py [--graphs 2] [--seconds 120] [--samples-per-insert K]
        [--encoder mlp] [--replay-capacity N] [--json OUT]
"""

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

from piano_graph.processes import LoggedProcess

SOURCE = re.compile(r"(/g\d+): published (\d+), received (\d+), stored (\d+), dropped (\d+)")
UPDATES = re.compile(r"at exit: (\d+) updates for (\d+) transitions")


def rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` and its descendants, in MB."""
    total, stack = 0, [pid]
    while stack:
        current = stack.pop()
        try:
            status = Path(f"/proc/{current}/status").read_text()
            children = Path(f"/proc/{current}/task/{current}/children").read_text().split()
        except OSError:
            continue
        total += int(re.search(r"VmRSS:\s+(\d+)", status).group(1)) if "VmRSS" in status else 0
        stack += [int(child) for child in children]
    return total / 1024


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graphs", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--samples-per-insert", type=float, default=0.0)
    parser.add_argument("--encoder", default="mlp")
    parser.add_argument("--piece", default="twinkle")
    parser.add_argument("--warmup", type=int, default=256)
    parser.add_argument("--replay-capacity", type=int, default=1_000_000)
    parser.add_argument("--memory-interval", type=float, default=60.0)
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args()
    if not 1 <= args.graphs <= 8:
        sys.exit("live_learning: --graphs is 1 to 8 (the launch file's groups)")
    folder = Path(tempfile.mkdtemp(prefix="live_learning_"))
    env = dict(os.environ, ROS_LOG_DIR=str(folder / "ros_log"), PYTHONUNBUFFERED="1")
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    graphs = ",".join(f"/g{k}" for k in range(args.graphs))
    learner = LoggedProcess(
        ["ros2", "run", "piano_policy", "learner_node", "--ros-args",
         "-p", f"graphs:=[{graphs}]", "-p", f"encoder:={args.encoder}",
         "-p", f"samples_per_insert:={args.samples_per_insert}", "-p", f"warmup:={args.warmup}",
         "-p", f"replay_capacity:={args.replay_capacity}",
         "-p", f"out:={folder / 'learner'}", "-p", "report_interval:=10.0"],
        folder / "learner.log", env=env,
    )  # fmt: skip
    launch = None
    try:
        learner.wait_for("learning live from", timeout=120)
        launch = LoggedProcess(
            ["ros2", "launch", "piano_graph", "training.launch.yaml", "learner:=false",
             f"graphs:={args.graphs}", f"piece:={args.piece}", f"encoder:={args.encoder}"],
            folder / "graphs.log", env=env,
        )  # fmt: skip
        learner.wait_for(r"updates for [1-9]\d* transitions", timeout=120)  # the graphs play
        rss_start = rss_mb(learner.pid)
        started, series = time.monotonic(), []
        while (left := args.seconds - (time.monotonic() - started)) > 0:
            time.sleep(min(left, args.memory_interval))
            series.append([round(time.monotonic() - started), round(rss_mb(learner.pid), 1)])
        rss_end = series[-1][1]
        launch.stop()
        launch = None
        learner.stop(timeout=60)
        exit_line = learner.wait_for("at exit: .*", timeout=10).group(0)
    finally:
        if launch is not None:
            launch.stop()
        learner.stop()
    updates, stored = map(int, UPDATES.search(exit_line).groups())
    sources = SOURCE.findall(exit_line)
    played = sum(int(s[1]) for s in sources)
    figures = {
        "graphs": args.graphs,
        "seconds": args.seconds,
        "samples_per_insert": args.samples_per_insert,
        "encoder": args.encoder,
        "warmup": args.warmup,
        "replay_capacity": args.replay_capacity,
        "steps_played": played,
        "transitions_stored": stored,
        "transitions_lost": played - stored,
        "updates": updates,
        "updates_per_step": updates / max(played, 1),
        "updates_per_step_past_warmup": updates / max(stored - args.warmup, 1),
        "per_graph": {
            name: dict(zip(("published", "received", "stored", "dropped"), map(int, counts)))
            for name, *counts in sources
        },
        "learner_rss_mb_start": round(rss_start, 1),
        "learner_rss_mb_end": rss_end,
        "learner_rss_mb_series": series,
    }
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

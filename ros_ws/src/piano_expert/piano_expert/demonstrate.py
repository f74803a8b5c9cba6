"""Records the expert's demonstration of a piece: one performance through the whole graph.

    ros2 run piano_expert demonstrate --piece twinkle --out runs/demo [--seed 0] [--search]

The graph is piano_graph's performance.launch.yaml with the expert as player; the bag
(OUT/bag) is what ``train --demonstrations`` and ``learner_node -p demonstrations:=[...]``
learn from, and OUT/report.json says how well the expert played it.
"""

import argparse
import json
import sys
from pathlib import Path

from piano_eval.evaluation import summary_line
from piano_graph.performance import PerformanceError, perform


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="demonstrate", description=__doc__.splitlines()[0])
    parser.add_argument("--piece", required=True, help="repertoire name or MIDI path")
    parser.add_argument("--out", type=Path, required=True, help="output folder (bag, report)")
    parser.add_argument("--seed", type=int, default=0, help="the sim's episode seed")
    parser.add_argument(
        "--search",
        action="store_true",
        help="search the forearm commands through a copy of the simulation (about 50x slower)",
    )
    parser.add_argument(
        "--timeout", type=float, help="seconds before giving up (600; 3600 with --search)"
    )
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    timeout = args.timeout or (3600.0 if args.search else 600.0)
    if (args.out / "bag").exists():
        print(f"demonstrate: {args.out / 'bag'} exists already; choose another --out")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    arguments = {
        "piece": args.piece,
        "player": "expert",
        "seed": str(args.seed),
        "search": str(args.search).lower(),
    }
    try:
        bag, report = perform(arguments, args.out, timeout, announce=lambda _line: None)
    except PerformanceError as error:
        print(f"demonstrate: no demonstration recorded: {error}")
        return 1
    print(f"demonstrate: {summary_line(json.loads(report.read_text()))}\ndemonstrate: bag {bag}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

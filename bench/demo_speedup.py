"""How much the expert's demonstrations speed up DroQ: steps to a key F1 threshold, with and
without them, on the same piece, seeds and budget.

Records one expert performance through the graph (``ros2 run piano_expert demonstrate``), then
trains each seed twice in-process with piano_policy.train's Trainer: from scratch, and with the
bag as demonstrations (behaviour-cloning pretraining, then demo_ratio of every batch from it,
a behaviour-cloning term of weight --bc-weight in the actor loss, and a low initial temperature:
the cloned policy is nearly deterministic, and DroQ's entropy bonus at temperature 1 or an
unanchored first actor step undoes the cloning within a few updates).
Each run is evaluated every --eval-interval steps and stops at the threshold or the budget; a
run that never reaches it reports None steps and its best key F1.

    python bench/demo_speedup.py [--piece twinkle] [--budget 50000] [--seeds 0 1]
        [--threshold 0.9] [--bc-weight 60] [--demo-temperature 0.01] [--json OUT]
"""

import argparse
import csv
import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def record_demonstration(piece: str, out: Path) -> tuple[Path, dict]:
    """The bag and report of one expert performance of ``piece`` through the graph."""
    cmd = ["ros2", "run", "piano_expert", "demonstrate", "--piece", piece, "--out", str(out)]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if result.returncode:
        sys.exit(f"demo_speedup: the expert's performance failed:\n{result.stdout[-2000:]}")
    return out / "bag", json.loads((out / "report.json").read_text())


def steps_to_threshold(config, threshold: float) -> dict:
    """Trains ``config`` in chunks of its eval interval until key F1 >= threshold or the budget.

    Returns:
        steps_to_threshold (None if not reached), best_key_f1, and key F1 per evaluated step.
    """
    from torch.utils.tensorboard import SummaryWriter

    from piano_policy.train import Trainer

    trainer = Trainer(config)
    curve = {}
    try:
        trainer.start()
        with SummaryWriter(str(Path(config.out) / "tensorboard")) as writer:
            while trainer.step < config.steps:
                stop = min(trainer.step + config.eval_interval, config.steps)
                trainer.config = dataclasses.replace(config, steps=stop)
                trainer.run(writer)
                with open(Path(config.out) / "metrics.csv", newline="") as file:
                    last = list(csv.DictReader(file))[-1]
                curve[int(last["step"])] = float(last["key_f1"])
                if curve[int(last["step"])] >= threshold:
                    break
    finally:
        trainer.close()
    reached = [step for step, f1 in curve.items() if f1 >= threshold]
    return {
        "steps_to_threshold": reached[0] if reached else None,
        "best_key_f1": max(curve.values()),
        "key_f1": curve,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--piece", default="twinkle")
    parser.add_argument("--budget", type=int, default=50000, help="env steps per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--threshold", type=float, default=0.9, help="key F1 to reach")
    parser.add_argument("--eval-interval", type=int, default=2500)
    parser.add_argument("--warmup", type=int, default=5000)
    parser.add_argument("--bc-updates", type=int, default=2000)
    parser.add_argument("--demo-ratio", type=float, default=0.5)
    parser.add_argument("--bc-weight", type=float, default=60.0, help="DroQConfig.bc_weight")
    parser.add_argument(
        "--demo-temperature", type=float, default=0.01, help="initial temperature with demos"
    )
    parser.add_argument("--encoder", default="mlp")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", help="directory of the runs (default: a temporary one)")
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args()

    from piano_policy.droq import DroQConfig
    from piano_policy.networks import NetworkConfig
    from piano_policy.train import TrainConfig

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    out = Path(args.out or tempfile.mkdtemp(prefix="demo_speedup_"))
    bag, expert = record_demonstration(args.piece, out / "expert")
    print(f"expert: key F1 {expert['key_f1']:.3f} over {expert['steps']} steps ({bag})")
    results = {"with_demos": {}, "from_scratch": {}}
    arms = {
        "with_demos": ((str(bag),), DroQConfig(
            bc_weight=args.bc_weight, initial_temperature=args.demo_temperature
        )),
        "from_scratch": ((), DroQConfig()),
    }  # fmt: skip
    for seed in args.seeds:
        for arm, (demonstrations, droq) in arms.items():
            config = TrainConfig(
                piece=args.piece,
                steps=args.budget,
                warmup=args.warmup,
                seed=seed,
                eval_interval=args.eval_interval,
                checkpoint_interval=args.budget,
                replay_capacity=max(args.budget, 1000),
                out=str(out / f"{arm}_seed{seed}"),
                threads=args.threads,
                demonstrations=demonstrations,
                bc_updates=args.bc_updates,
                demo_ratio=args.demo_ratio,
                network=NetworkConfig(encoder=args.encoder),
                droq=droq,
            )
            results[arm][seed] = run = steps_to_threshold(config, args.threshold)
            print(
                f"{arm} seed {seed}: steps to key F1 {args.threshold}: "
                f"{run['steps_to_threshold']}, best key F1 {run['best_key_f1']:.3f}"
            )
    summary = {
        **results,
        "budget": args.budget,
        "threshold": args.threshold,
        "piece": args.piece,
        "expert_key_f1": expert["key_f1"],
        "with_demos_recipe": {
            "bc_updates": args.bc_updates,
            "demo_ratio": args.demo_ratio,
            "bc_weight": args.bc_weight,
            "initial_temperature": args.demo_temperature,
        },
    }
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()

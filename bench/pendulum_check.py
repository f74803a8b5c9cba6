"""Learning check: DroQ on Pendulum-v1 holds an average return above -300 by 15,000 steps.

Runs ``piano_policy.train`` through its CLI (mlp encoder, the DroQ defaults except γ = 0.99 and
a 1,000-step warm-up, one update per step), evaluates the deterministic policy every 1,000 steps
on 10 episodes, and passes when the mean of its last 5 evaluations (steps 11,000 to 15,000)
exceeds the threshold: a sustained result, not one lucky evaluation. It takes minutes on a CPU,
so it is a script, not a test.

    python bench/pendulum_check.py [--json OUT.json] [--out RUN_DIR]
"""

import argparse
import csv
import json
import sys
import tempfile
import time

from piano_policy.train import main as train

THRESHOLD = -300.0
STEPS = 15_000
SUSTAINED = 5  # the last evaluations whose mean must exceed THRESHOLD


def run(out_dir: str) -> dict:
    """Trains and returns the evaluation curve and the verdict."""
    start = time.perf_counter()
    status = train(
        [
            "--env",
            "gymnasium:Pendulum-v1",
            "--encoder",
            "mlp",
            "--gamma",
            "0.99",
            "--steps",
            str(STEPS),
            "--warmup",
            "1000",
            "--utd-ratio",
            "1",
            "--eval-interval",
            "1000",
            "--eval-episodes",
            "10",
            "--checkpoint-interval",
            str(STEPS),
            "--seed",
            "0",
            "--threads",
            "1",
            "--out",
            out_dir,
        ]
    )
    if status:
        raise SystemExit(f"training failed with status {status}")
    with open(f"{out_dir}/metrics.csv", newline="") as file:
        curve = [(int(r["step"]), float(r["eval_episode_return"])) for r in csv.DictReader(file)]
    last = curve[-SUSTAINED:]
    sustained = sum(value for _, value in last) / len(last)
    best_step, best = max(curve, key=lambda point: point[1])
    return {
        "threshold": THRESHOLD,
        "steps": STEPS,
        "eval_returns": curve,
        "sustained_steps": [step for step, _ in last],
        "sustained_return": sustained,
        "best_return": best,
        "best_step": best_step,
        "passed": len(last) == SUSTAINED and sustained > THRESHOLD,
        "wall_seconds": time.perf_counter() - start,
    }


def main(argv=None) -> int:
    """Runs the check; exit status 0 when it passes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the result here")
    parser.add_argument("--out", help="run directory (default: a temporary one)")
    args = parser.parse_args(argv)
    if args.out:
        result = run(args.out)
    else:
        with tempfile.TemporaryDirectory() as out_dir:
            result = run(out_dir)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as file:
            file.write(text + "\n")
    print("PASS" if result["passed"] else "FAIL", file=sys.stderr)
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())

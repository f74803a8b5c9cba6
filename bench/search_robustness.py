"""Key F1 of the expert's plan with the forearm offsets of its search, moved a little.

``piano_expert.forearm_search`` finds, in one clean episode, the forearm offsets that raise a
piece's key F1 (Für Elise: 0.655 for the plan, 0.774 with the offsets). A student distilled
from that teacher learns the offsets only up to some error. This plays the plan with the
search's offsets plus seeded Gaussian noise of each standard deviation on every offset (m),
``--repeats`` times each, and the plan with the same noise alone (the like-for-like
baseline), and the plan and the offsets as found, in-process, deterministic
otherwise (``piano_eval.episodes.play_episode``, seed 0): if the gain survives no error that a
network makes, no student of that teacher can keep it.

The search takes about 50 times the plan's time (Für Elise: about 14 minutes on one core);
``--offsets FILE.npy`` reads offsets found before (``distill --teacher search`` keeps them in
its run's ``teachers/``).

Usage: python bench/search_robustness.py [--piece fur_elise] [--offsets FILE.npy]
       [--sigmas 0.0005 0.002 0.005] [--repeats 3] [--json OUT.json]
"""

import argparse
import json
import sys
from pathlib import Path

# Runs from a plain checkout too: the packages' source folders stand in for an install.
_SRC = Path(__file__).resolve().parents[1] / "ros_ws" / "src"
for _package in ("piano_sim", "piano_score", "piano_eval", "piano_expert", "piano_policy"):
    if (_SRC / _package).is_dir() and str(_SRC / _package) not in sys.path:
        sys.path.insert(0, str(_SRC / _package))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from piano_eval.episodes import play_episode  # noqa: E402
from piano_policy.envs import PIANO, make_env  # noqa: E402
from piano_policy.residual import ExpertBase, search_offsets  # noqa: E402


def main(argv=None) -> int:
    """Prints the key F1 (P, R) of each row and writes them to ``--json``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--piece", default="fur_elise")
    parser.add_argument("--offsets", type=Path, default=None, help="offsets found before (.npy)")
    parser.add_argument("--sigmas", type=float, nargs="+", default=[0.0005, 0.002, 0.005])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0, help="seeds the noise")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    env = make_env(PIANO, args.piece, {}, seed=0).unwrapped
    trajectory = env.task.trajectory
    offsets = np.load(args.offsets) if args.offsets is not None else search_offsets(env)
    rng = np.random.default_rng(args.seed)
    rows = []

    def play(name, played_offsets):
        player = ExpertBase(trajectory, env.physics, played_offsets).expert
        scores = play_episode(env, player, seed=0).scores()
        row = {"row": name, **{k: scores[k] for k in ("key_f1", "key_precision", "key_recall")}}
        rows.append(row)
        print(
            f"{name:28s} key F1 {row['key_f1']:.3f} (P {row['key_precision']:.3f}, "
            f"R {row['key_recall']:.3f})",
            flush=True,
        )

    play("plan", None)
    play("plan + search offsets", offsets)
    for sigma in args.sigmas:
        for repeat in range(args.repeats):
            noise = sigma * rng.standard_normal(offsets.shape)
            play(f"offsets + N(0, {sigma * 1000:g} mm) #{repeat}", offsets + noise)
            play(f"plan + the same noise #{repeat}", noise)
    if args.json is not None:
        args.json.write_text(json.dumps({"piece": args.piece, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

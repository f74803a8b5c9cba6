"""Per-step time of a checkpoint's player: its network, and for a residual the expert inside.

Plays one deterministic episode of ``--piece`` with ``--checkpoint`` in-process (one torch
thread, the CPU, as the policy node runs it) and times, at every step, the network's action
from the observation and, for a residual player, the expert's command it corrects (the IK
from the measured joints), each alone. Prints the median and p99 of each in ms and the ratio
of the expert's median to the network's.

Usage: python bench/player_latency.py --checkpoint C [--piece P] [--json OUT.json]
"""

import argparse
import json
import sys
import time
from pathlib import Path

# Runs from a plain checkout too: the packages' source folders stand in for an install.
_SRC = Path(__file__).resolve().parents[1] / "ros_ws" / "src"
for _package in ("piano_sim", "piano_score", "piano_eval", "piano_expert", "piano_policy"):
    if (_SRC / _package).is_dir() and str(_SRC / _package) not in sys.path:
        sys.path.insert(0, str(_SRC / _package))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from piano_policy.envs import PIANO, make_env  # noqa: E402
from piano_policy.network_player import NetworkPlayer  # noqa: E402
from piano_sim.observation import flatten_observation  # noqa: E402


def step_times(checkpoint: str, piece: str) -> dict[str, np.ndarray]:
    """Seconds per step of the network and (for a residual) of its expert, over one episode."""
    env = make_env(PIANO, piece, {}, seed=0).unwrapped
    player = NetworkPlayer.from_checkpoint(checkpoint, env)
    env.reset(seed=0)
    times = {"network": [], "expert": []}
    for step in range(env.num_steps):
        task, joints = env.task, env.physics.joint_positions
        observation = flatten_observation(task.observation(task.goal()))
        started = time.perf_counter()
        player.policy.act(observation)
        times["network"].append(time.perf_counter() - started)
        if player.base is not None:
            started = time.perf_counter()
            player.base.command(step, joints)
            times["expert"].append(time.perf_counter() - started)
        env.step_command(player.act(step, joints))
    return {name: np.array(values) for name, values in times.items() if values}


def main(argv=None) -> int:
    """Prints the figures and writes them to ``--json``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--piece", default="twinkle")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    result = {"checkpoint": args.checkpoint, "piece": args.piece}
    for name, seconds in step_times(args.checkpoint, args.piece).items():
        result[f"{name}_p50_ms"] = float(np.median(seconds) * 1000)
        result[f"{name}_p99_ms"] = float(np.percentile(seconds, 99) * 1000)
        print(
            f"{name:8s} p50 {result[f'{name}_p50_ms']:7.2f} ms   "
            f"p99 {result[f'{name}_p99_ms']:7.2f} ms   ({len(seconds)} steps)"
        )
    if "expert_p50_ms" in result:
        result["expert_over_network_p50"] = result["expert_p50_ms"] / result["network_p50_ms"]
        print(
            f"the expert's median step is {result['expert_over_network_p50']:.1f}x the network's"
        )
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Plays a player once on every piece of a folder: key and pedal P/R/F1 per piece and the mean
(``ros2 run piano_policy assess``).

The folder is one that ``ros2 run piano_score pieces`` writes (its ``pieces.json`` lists the
MIDI files), or any pieces named on the command line. Each piece is one deterministic episode
of the in-process piano env, seed 0 (``piano_eval.episodes.play_episode``), played by a plain
checkpoint (``NetworkPlayer``) or, with ``--expert``, by the expert's plan, the teacher a
student reads against. Scores are RoboPianist's frame means; "skipped" counts the notes the
expert cannot finger. ``silent_key_f1`` is the key F1 of pressing no key over the same frames
(the share of frames that ask for no key; its precision is 1 by the metric's convention), the
floor a player's F1 reads against.

    ros2 run piano_policy assess --pieces runs/pieces/heldout --checkpoint generalist.pt
    ros2 run piano_policy assess --pieces runs/pieces/heldout --expert --json expert.json
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from piano_eval.episodes import play_episode
from piano_eval.metrics import precision_recall_f1
from piano_policy.checkpoint import CheckpointError
from piano_policy.config import ConfigError
from piano_policy.distill import mean_scores, pieces_of
from piano_policy.envs import PIANO, EnvSpecError, make_env
from piano_policy.network_player import NetworkPlayer

_SHOWN = ("key_precision", "key_recall", "key_f1", "silent_key_f1")


def assess_piece(piece: str, checkpoint: str | None) -> dict:
    """One deterministic episode of ``piece`` by the checkpoint (the expert if None): its
    scores, the notes the expert skips, the steps and the wall seconds."""
    from piano_expert.expert import Expert

    env = make_env(PIANO, piece, {}, seed=0).unwrapped
    expert = Expert(env.task.trajectory, env.physics)
    player = expert if checkpoint is None else NetworkPlayer.from_checkpoint(checkpoint, env)
    started = time.perf_counter()
    episode = play_episode(env, player, seed=0)
    _, _, silent_f1 = precision_recall_f1(episode.goal_keys, np.zeros_like(episode.goal_keys))
    return {
        **episode.scores(),
        "silent_key_f1": silent_f1,
        "skipped_notes": len(expert.skipped_notes),
        "steps": len(episode),
        "wall_s": round(time.perf_counter() - started, 2),
    }


def assess(pieces: list[str], checkpoint: str | None, progress=print) -> dict:
    """Every piece's result (by name) and their ``mean``."""
    results = {}
    for piece in pieces:
        result = assess_piece(piece, checkpoint)
        results[Path(piece).stem] = result
        progress(_line(Path(piece).stem, result))
    played = [results[Path(p).stem] for p in pieces]
    results["mean"] = {
        **mean_scores(played),
        "silent_key_f1": float(np.mean([r["silent_key_f1"] for r in played])),
    }
    progress(_line("mean", results["mean"]))
    return results


def _line(name: str, result: dict) -> str:
    return f"{name:44s}" + "".join(f"{result[k]:10.3f}" for k in _SHOWN)


def main(argv=None) -> int:
    """Entry point: plays the pieces, prints the table, optionally writes JSON."""
    torch.set_num_threads(1)
    parser = argparse.ArgumentParser(prog="assess", description=__doc__.splitlines()[0])
    parser.add_argument("--pieces", nargs="+", required=True, help="a folder of pieces, or pieces")
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument("--checkpoint", help="a plain actor checkpoint")
    who.add_argument("--expert", action="store_true", help="the expert's plan plays")
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)
    try:
        pieces = [p for spec in args.pieces for p in pieces_of(spec)]
        print(
            f"{'piece':44s}"
            + "".join(f"{k:>10s}" for k in ("key P", "key R", "key F1", "silent F1"))
        )
        results = assess(pieces, None if args.expert else args.checkpoint)
    except (ConfigError, EnvSpecError, CheckpointError, OSError) as error:
        print(f"assess: error: {error}", file=sys.stderr)
        return 2
    if args.json is not None:
        player = "expert" if args.expert else str(args.checkpoint)
        args.json.write_text(json.dumps({"player": player, **results}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

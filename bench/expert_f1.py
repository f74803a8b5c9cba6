"""Key and pedal precision, recall and F1 of the scripted IK expert on the repertoire.

Each piece is played for one full episode by ``piano_expert.expert.Expert`` in the in-process
environment (``piano_sim.env.make_env``, default options) through
``piano_eval.episodes.play_episode`` and scored frame by frame (``Episode.scores``, with
``piano_eval.metrics``), as RoboPianist evaluates a policy. "skip" counts the notes the expert
skips (no finger can play them).

With ``--search`` the expert's forearm commands are searched through a copy of the simulation
as it plays (``piano_expert.forearm_search``, about 50 simulated steps per step played);
``--search-setting NAME=VALUE ...`` changes its ``SearchConfig`` (e.g. ``samples=24``).

Usage: python bench/expert_f1.py [--pieces twinkle fur_elise ...] [--search]
       [--search-setting NAME=VALUE ...] [--jobs N] [--json OUT.json]
"""

import argparse
import functools
import json
import multiprocessing
import sys
import time
from pathlib import Path

# Runs from a plain checkout too: the packages' source folders stand in for an install.
_SRC = Path(__file__).resolve().parents[1] / "ros_ws" / "src"
for _package in ("piano_sim", "piano_score", "piano_eval", "piano_expert"):
    if (_SRC / _package).is_dir() and str(_SRC / _package) not in sys.path:
        sys.path.insert(0, str(_SRC / _package))

from piano_eval.episodes import play_episode  # noqa: E402
from piano_expert.expert import Expert  # noqa: E402
from piano_expert.forearm_search import ForearmSearch, SearchConfig  # noqa: E402
from piano_score.music import load_score, repertoire  # noqa: E402
from piano_sim.env import make_env  # noqa: E402

_COLUMNS = (
    ("key P", "key_precision"),
    ("key R", "key_recall"),
    ("key F1", "key_f1"),
    ("ped P", "sustain_precision"),
    ("ped R", "sustain_recall"),
    ("ped F1", "sustain_f1"),
    ("skip", "skipped_notes"),
    ("plan s", "plan_s"),
    ("play s", "play_s"),
)


def _cell(value) -> str:
    if value is None:  # a pedal score of a piece without pedal
        return f"{'n/a':>9s}"
    return f"{value:9d}" if isinstance(value, int) else f"{value:9.3f}"


def score_piece(piece: str, search: SearchConfig | None = None) -> dict:
    """Plays ``piece`` once with the expert (its forearms searched with ``search`` unless
    None); its key and sustain P/R/F1, the notes it skipped and timings."""
    trajectory = load_score(piece).trajectory()
    env = make_env(trajectory, seed=0)
    start = time.perf_counter()
    expert = Expert(trajectory, env.physics)
    player = expert if search is None else ForearmSearch(expert, env.physics, search)
    planned = time.perf_counter()
    episode = play_episode(env, player, seed=0)
    played = time.perf_counter()
    return {
        **episode.scores(),
        "skipped_notes": len(expert.skipped_notes),
        "steps": len(episode),
        "plan_s": planned - start,
        "play_s": played - planned,
    }


def main(argv=None) -> int:
    """Scores the pieces named on the command line (default: the whole repertoire)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pieces", nargs="+", default=None, help="default: the repertoire")
    parser.add_argument("--search", action="store_true", help="search the forearm commands")
    parser.add_argument(
        "--search-setting", nargs="+", default=[], metavar="NAME=VALUE", help="SearchConfig"
    )
    parser.add_argument("--jobs", type=int, default=1, help="pieces played at once")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    pieces = args.pieces or repertoire()
    search = SearchConfig.from_settings(args.search_setting) if args.search else None
    results = {}
    print(f"{'piece':28s}" + "".join(f"{name:>9s}" for name, _ in _COLUMNS))
    with multiprocessing.Pool(args.jobs) as pool:
        scores = pool.imap(functools.partial(score_piece, search=search), pieces)
        for piece, result in zip(pieces, scores, strict=True):
            results[piece] = result
            print(f"{piece:28s}" + "".join(_cell(result[k]) for _, k in _COLUMNS), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

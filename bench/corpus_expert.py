"""Whether the expert can play the generalist's pieces: key P/R/F1 of etudes and held-out works.

Writes the first `--etudes` etudes of `piano_score.etudes.etudes(seed)` (the kinds in turn)
and the held-out excerpts (`piano_score.corpus.heldout_pieces`, all by default) as MIDI files with
`ros2 run piano_score pieces`' writer, loads each back as any MIDI file (the planner fingers
it) and plays it once with the expert's plan (no forearm search) through
``bench/expert_f1.score_piece``: one full episode in the in-process environment, scored frame
by frame as RoboPianist does. "skip" counts the notes the expert skips (no finger).

Usage: python bench/corpus_expert.py [--etudes 10] [--seed 0] [--heldout NAME ...]
       [--json docs/data/corpus_expert.json]
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from expert_f1 import score_piece  # noqa: E402 - puts the packages' sources on the path

from piano_score.corpus import convert, heldout_pieces  # noqa: E402
from piano_score.etudes import etudes  # noqa: E402
from piano_score.midi import write_midi  # noqa: E402

_COLUMNS = ("key_precision", "key_recall", "key_f1", "skipped_notes", "steps", "play_s")


def main(argv=None) -> int:
    """Plays the pieces and prints (and optionally writes) their scores."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--etudes", type=int, default=10, help="etudes, the kinds in turn")
    parser.add_argument("--seed", type=int, default=0, help="the etudes' seed")
    parser.add_argument("--heldout", nargs="*", default=None, help="default: all")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    heldout = {p.name: p for p in heldout_pieces()}
    names = list(heldout) if args.heldout is None else args.heldout
    unknown = [name for name in names if name not in heldout]
    if unknown:
        parser.error(f"not held-out works: {', '.join(unknown)}")
    scores = [("etude", s) for s in etudes(args.seed, args.etudes)]
    scores += [("heldout", convert(heldout[name]).score) for name in names]
    results = {}
    print(f"{'piece':40s}" + "".join(f"{c.replace('key_', ''):>10s}" for c in _COLUMNS))
    with tempfile.TemporaryDirectory() as folder:
        for split, score in scores:
            path = Path(folder) / f"{score.name}.mid"
            write_midi(score, path)
            start = time.perf_counter()
            result = score_piece(str(path))
            results[score.name] = {
                "split": split,
                "seconds": round(score.duration, 3),
                "notes": len(score.notes),
                **{k: result[k] for k in _COLUMNS},
                "wall_s": round(time.perf_counter() - start, 1),
            }
            cells = [
                f"{result[c]:10.3f}" if isinstance(result[c], float) else f"{result[c]:10d}"
                for c in _COLUMNS
            ]
            print(f"{score.name:40s}" + "".join(cells), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

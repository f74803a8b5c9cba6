"""pieces: write the generalist's training or held-out pieces as MIDI files, and list them.

    pieces --split train [--count 40] [--seed 0] [--etude-share 0.5] [--repertoire] --out DIR
    pieces --split heldout --out DIR

--split train writes `count` pieces: generated etudes (piano_score.etudes, a share of
--etude-share) and excerpts of the corpus's training folders (piano_score.corpus, drawn from
--seed), and with --repertoire the built-in pieces too; --split heldout writes the held-out
excerpts. Each piece is DIR/<name>.mid (piano_score.midi's convention: hands, no fingers: the
planner fingers them when loaded, as any MIDI file). DIR/pieces.json lists every piece (source,
seconds, notes per hand after the fingering planner, notes it cannot reach, what conversion
changed) and the corpus works skipped with the reason; the same table prints.
"""

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

from piano_score import cli
from piano_score.corpus import (
    EXCERPT_SECONDS,
    Conversion,
    convert_pieces,
    heldout_pieces,
    training_order,
)
from piano_score.etudes import etudes
from piano_score.midi import write_midi
from piano_score.notes import LEFT, RIGHT, ScoreError
from piano_score.repertoire import load_piece, repertoire
from piano_score.score import Score

TRAIN, HELDOUT = "train", "heldout"
MANIFEST = "pieces.json"


@dataclass(frozen=True)
class Entry:
    """A piece to write: its score, where it comes from, and what conversion changed."""

    score: Score
    source: str  # "etude", "corpus:<path>[#number]" or "repertoire"
    changes: dict = field(default_factory=dict)


def _corpus_entry(conversion: Conversion) -> Entry:
    piece = conversion.piece
    where = piece.path if piece.number is None else f"{piece.path}#{piece.number}"
    changes = {
        "seconds_in_full": conversion.seconds_in_full,
        "octave_shifted": conversion.octave_shifted,
        "grace_dropped": conversion.grace_dropped,
        "unisons_merged": conversion.unisons_merged,
    }
    return Entry(conversion.score, f"corpus:{where}", changes)


def training_entries(
    seed: int, count: int, etude_share: float, excerpt_seconds: float, with_repertoire: bool
) -> tuple[list[Entry], list]:
    """The training pieces: etudes, then corpus excerpts, then (optionally) the repertoire."""
    if count < 0:
        raise ScoreError(f"--count must be >= 0, got {count}")
    if not 0 <= etude_share <= 1:
        raise ScoreError(f"--etude-share must be in 0..1, got {etude_share}")
    etude_count = round(count * etude_share)
    entries = [Entry(score, "etude") for score in etudes(seed, etude_count)]
    conversions, skipped = convert_pieces(
        training_order(seed), excerpt_seconds, count=count - etude_count
    )
    entries += [_corpus_entry(c) for c in conversions]
    if with_repertoire:
        entries += [Entry(load_piece(name), "repertoire") for name in repertoire()]
    return entries, skipped


def heldout_entries(excerpt_seconds: float) -> tuple[list[Entry], list]:
    """The held-out excerpts."""
    conversions, skipped = convert_pieces(heldout_pieces(), excerpt_seconds)
    return [_corpus_entry(c) for c in conversions], skipped


def describe(entry: Entry) -> dict:
    """The manifest's record of a piece: its facts after the fingering planner."""
    fingering = entry.score.with_fingering("annotated")
    hands = [n.hand for n in fingering.score.notes]
    return {
        "name": entry.score.name,
        "file": f"{entry.score.name}.mid",
        "source": entry.source,
        "seconds": round(entry.score.duration, 3),
        "notes": len(entry.score.notes),
        "right": hands.count(RIGHT),
        "left": hands.count(LEFT),
        "unreachable": len(fingering.unreachable),
        **entry.changes,
    }


def write_pieces(entries: list[Entry], skipped: list, out: Path) -> dict:
    """Writes each piece's MIDI file and the manifest into `out`; the manifest."""
    out.mkdir(parents=True, exist_ok=True)
    records = []
    for entry in entries:
        write_midi(entry.score, out / f"{entry.score.name}.mid")
        records.append(describe(entry))
    manifest = {
        "pieces": records,
        "skipped": [{"work": s.piece.name, "reason": s.reason} for s in skipped],
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return manifest


def only_named(entries: list[Entry], names: list[str]) -> list[Entry]:
    """The entries of the pieces named, in the split's order.

    Raises:
        ScoreError: a name is not a piece of the split.
    """
    found = {entry.score.name for entry in entries}
    missing = [name for name in names if name not in found]
    if missing:
        raise ScoreError(f"--only: no piece {', '.join(missing)} in this split")
    wanted = set(names)
    return [entry for entry in entries if entry.score.name in wanted]


def _table(manifest: dict) -> list[str]:
    lines = [f"{'piece':48s} {'seconds':>7s} {'notes':>5s} {'right':>5s} {'left':>5s} {'unr':>4s}"]
    for r in manifest["pieces"]:
        lines.append(
            f"{r['name']:48s} {r['seconds']:7.2f} {r['notes']:5d} {r['right']:5d} {r['left']:5d}"
            f" {r['unreachable']:4d}"
        )
    lines += [f"skipped {s['work']}: {s['reason']}" for s in manifest["skipped"]]
    return lines


def main(argv=None) -> int:
    """Entry point of `pieces`."""
    parser = argparse.ArgumentParser(prog="pieces", description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=(TRAIN, HELDOUT), required=True)
    parser.add_argument("--out", type=Path, required=True, help="the folder to write into")
    parser.add_argument("--count", type=int, default=None, help="train: pieces (default 40)")
    parser.add_argument("--seed", type=int, default=None, help="train: the draw (default 0)")
    parser.add_argument(
        "--etude-share", type=float, default=None, help="train: share of etudes (default 0.5)"
    )
    parser.add_argument("--repertoire", action="store_true", help="train: add the repertoire")
    parser.add_argument(
        "--seconds", type=float, default=EXCERPT_SECONDS, help="length of a corpus excerpt"
    )
    parser.add_argument(
        "--only", nargs="+", default=None, metavar="NAME", help="write only these pieces"
    )
    args = parser.parse_args(argv)
    train_only = {"--count": args.count, "--seed": args.seed, "--etude-share": args.etude_share}
    if args.split == HELDOUT:
        given = [flag for flag, value in train_only.items() if value is not None]
        if args.repertoire:
            given.append("--repertoire")
        if given:
            parser.error(f"{', '.join(given)}: only with --split train (held-out is fixed)")

    def body():
        if args.split == TRAIN:
            entries, skipped = training_entries(
                seed=0 if args.seed is None else args.seed,
                count=40 if args.count is None else args.count,
                etude_share=0.5 if args.etude_share is None else args.etude_share,
                excerpt_seconds=args.seconds,
                with_repertoire=args.repertoire,
            )
        else:
            entries, skipped = heldout_entries(args.seconds)
        if args.only is not None:
            entries = only_named(entries, args.only)
        manifest = write_pieces(entries, skipped, args.out)
        print("\n".join(_table(manifest)))
        print(f"wrote {len(entries)} pieces to {args.out} ({len(skipped)} works skipped)")

    return cli.run("pieces", body)


if __name__ == "__main__":
    raise SystemExit(main())

"""``info``: prints what a bag holds, in the layout of ``ros2 bag info``."""

import argparse
import sys

from piano_eval.bag import BagError, info


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The command line of ``ros2 bag info``; its arguments go into ``parser`` if given (the
    ``ros2`` stand-in's ``bag info``)."""
    if parser is None:
        parser = argparse.ArgumentParser(prog="info", description=__doc__.splitlines()[0])
    parser.add_argument("bag", help="bag directory or .mcap file")
    return parser


def main(argv=None) -> int:
    """Prints the summary of a bag; exits with 1 if it is not a bag, 2 if it is damaged."""
    args = build_parser().parse_args(argv)
    try:
        summary = info(args.bag)
    except BagError as error:
        print(f"info: {error}", file=sys.stderr)
        return 1
    print(summary, end="")
    return 2 if summary.damage else 0


if __name__ == "__main__":
    sys.exit(main())

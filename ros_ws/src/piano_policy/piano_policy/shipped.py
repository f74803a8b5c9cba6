"""The trained players installed with the package, each with its model card.

``data/checkpoints/NAME.pt`` is an actor-only checkpoint (``Policy.save``) and
``data/checkpoints/NAME.md`` its model card: the command that trained it, its seeds, CPU time
and figures. ``PIECES`` names the piece each per-piece player was trained on; a piece without
one plays with the generalist where one ships.

    ros2 run piano_policy shipped            # the players, their pieces and cards
    ros2 run piano_policy shipped twinkle_student    # the checkpoint file of one
"""

import sys
from pathlib import Path

DIRECTORY = Path(__file__).resolve().parent / "data" / "checkpoints"
PIECES = {
    "fur_elise": "fur_elise_residual",
    "twinkle": "twinkle_joint_noise_student",
    "c_major_scale_one_hand": "c_major_scale_one_hand_student",
    "c_major_scale_two_hands": "c_major_scale_two_hands_refined",
    "d_major_scale_one_hand": "d_major_scale_one_hand_student",
    "d_major_scale_two_hands": "d_major_scale_two_hands_student",
}
"""piece (repertoire name) -> the name of its own player"""
GENERALIST = "generalist"
"""the player of any other piece, where it ships"""


def path(name: str) -> Path:
    """The checkpoint file of a shipped player (whether or not it is there)."""
    return DIRECTORY / f"{name}.pt"


def available() -> dict[str, Path]:
    """name -> checkpoint of every player installed."""
    return {p.stem: p for p in sorted(DIRECTORY.glob("*.pt"))}


def player_for(piece: str) -> Path | None:
    """The checkpoint that plays ``piece`` by default: its own where one ships, else the
    generalist's; None where neither is installed."""
    installed = available()
    own = PIECES.get(piece)
    if own in installed:
        return installed[own]
    return installed.get(GENERALIST)


def main(argv=None) -> int:
    """Lists the shipped players, or prints the checkpoint of the one named."""
    args = sys.argv[1:] if argv is None else argv
    if args:
        found = available().get(args[0])
        if found is None:
            names = ", ".join(available()) or "none"
            print(f"shipped: no player {args[0]!r} (installed: {names})", file=sys.stderr)
            return 2
        print(found)
        return 0
    pieces = {name: piece for piece, name in PIECES.items()}
    for name, checkpoint in available().items():
        plays = pieces.get(name, "any piece without its own" if name == GENERALIST else "-")
        card = checkpoint.with_suffix(".md")
        print(f"{name}: plays {plays}; {checkpoint}" + (f"; card {card}" if card.exists() else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``evaluate``: scores a recorded bag as the live evaluator did, with figures and audio.

Writes into OUTDIR (default ``<bag>_evaluation`` beside the bag): ``report.json`` (every
complete episode as the live evaluator's report.json, the incomplete ones apart, the episodes
that could not be scored with the reason, and the damage if any), and per episode N
``episode_N_piano_roll.png`` (goal against played, wrong and missed notes in their own
colours), ``episode_N_f1.png`` (F1 over time), ``episode_N_played.mid`` and, when fluidsynth
and a General MIDI soundfont are installed, ``episode_N_played.wav``. The bag is only read;
OUTDIR may not lie inside it. The pedal of a piece without pedal is not scored ("n/a").

Exit status: 0 done, 1 the bag cannot be evaluated, 2 the bag is damaged and only its
readable part was evaluated.
"""

import argparse
import sys
from pathlib import Path

from piano_eval import audio, report_plots
from piano_eval.bag import BagError
from piano_eval.bag.layout import METADATA_FILE
from piano_eval.evaluation import summary_line, write_report
from piano_eval.offline import BagEvaluation, EpisodeResult, evaluate_bag
from piano_graph.topics import DEFAULT_NAMESPACE

REPORT_FILE = "report.json"


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    parser = argparse.ArgumentParser(prog="evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="bag directory or .mcap file")
    parser.add_argument(
        "-o", "--output", type=Path, help="output directory (default: <bag>_evaluation)"
    )
    parser.add_argument(
        "--namespace", default=DEFAULT_NAMESPACE, help="namespace of the recorded graph"
    )
    parser.add_argument("--soundfont", type=Path, help="General MIDI .sf2 to render the audio")
    parser.add_argument("--no-audio", action="store_true", help="write no WAV")
    return parser


def recording_of(bag: Path) -> Path:
    """The recording a path belongs to: its bag directory, or the lone .mcap file."""
    if bag.is_file() and (bag.parent / METADATA_FILE).is_file():
        return bag.parent
    return bag


def default_output(bag: Path) -> Path:
    """``<bag>_evaluation`` beside the recording."""
    recording = recording_of(bag)
    return recording.with_name(recording.stem + "_evaluation")


def check_output(bag: Path, output: Path) -> None:
    """Refuses an output directory that is the recording or lies inside it.

    Raises:
        BagError: if writing there would touch the recording.
    """
    recording, target = recording_of(bag).resolve(), output.resolve()
    if target == recording or recording in target.parents:
        raise BagError(f"{output} lies inside the recording {bag}; write the evaluation beside it")


def write_episode_files(
    result: EpisodeResult, output: Path, with_audio: bool, soundfont=None
) -> list[Path]:
    """Writes the figures, the MIDI and (if `with_audio`) the WAV of an episode.

    Returns:
        The files written.

    Raises:
        AudioError: if the audio was asked for and cannot be rendered (the other files are
            written first).
    """
    stem = output / f"episode_{result.episode}"
    title = f"episode {result.episode} '{result.report['piece']}'"
    roll, curve, midi = (
        Path(f"{stem}_{name}") for name in ("piano_roll.png", "f1.png", "played.mid")
    )
    report_plots.save_piano_roll(
        roll, result.goal_frames, result.played_frames, result.control_timestep, title
    )
    sustain_f1 = result.step_sustain_f1 if result.report["sustain_applicable"] else None
    report_plots.save_f1_curve(
        curve, result.step_key_f1, sustain_f1, result.control_timestep, title
    )
    audio.write_midi(result.played_frames, result.control_timestep, midi, title)
    written = [roll, curve, midi]
    if with_audio:
        wav = Path(f"{stem}_played.wav")
        audio.render_wav(midi, wav, result.duration, soundfont)
        written.append(wav)
    return written


def write_evaluation(
    evaluation: BagEvaluation, output: Path, with_audio: bool = True, soundfont=None
) -> list[str]:
    """Writes report.json and every episode's files; returns the problems met with the audio.

    Without fluidsynth or a soundfont the WAVs are left out and one problem says why.
    """
    output.mkdir(parents=True, exist_ok=True)
    write_report(output / REPORT_FILE, evaluation.report())
    problems = []
    for result in evaluation.episodes:
        try:
            write_episode_files(result, output, with_audio, soundfont)
        except audio.AudioUnavailableError as error:
            problems.append(f"no audio: {error}")
            with_audio = False
        except audio.AudioError as error:
            problems.append(f"episode {result.episode}: no audio: {error}")
    return problems


def main(argv=None) -> int:
    """Evaluates a bag; see the module docstring for the files and the exit status."""
    args = build_parser().parse_args(argv)
    output = args.output or default_output(args.bag)
    try:
        check_output(args.bag, output)
        evaluation = evaluate_bag(args.bag, args.namespace)
    except BagError as error:
        print(f"evaluate: {error}", file=sys.stderr)
        return 1
    if evaluation.damage:
        print(
            f"evaluate: the bag is damaged, only its readable part was evaluated: "
            f"{evaluation.damage}",
            file=sys.stderr,
        )
    for result in evaluation.episodes:
        print(summary_line(result.report) + ("" if result.complete else " (incomplete)"))
    for episode, reason in evaluation.skipped:
        print(f"evaluate: episode {episode} not scored: {reason}", file=sys.stderr)
    try:
        problems = write_evaluation(evaluation, output, not args.no_audio, args.soundfont)
    except OSError as error:
        print(
            f"evaluate: cannot write {error.filename or output}: {error.strerror}", file=sys.stderr
        )
        return 1
    for problem in problems:
        print(f"evaluate: {problem}", file=sys.stderr)
    print(f"evaluate: wrote {output}")
    return 2 if evaluation.damage else 0


if __name__ == "__main__":
    sys.exit(main())

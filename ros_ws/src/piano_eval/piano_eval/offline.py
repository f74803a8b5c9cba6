"""Offline evaluation of a recorded bag: the live evaluator's numbers, from the recording.

The goal, keyboard and episode streams of the bag are decoded with the schemas the bag
carries (``mcap_ros2``, no ROS needed) and fed in recording order to the same
:class:`~piano_eval.evaluation.RunEvaluation` the live evaluator node uses, so an episode's
report equals the ``report.json`` the node wrote during the run. An episode that cannot be
scored (the recording started after its first steps) is listed with the reason. A damaged bag
is evaluated up to its first unreadable record or message, and the damage is reported. The bag
is only ever read.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from piano_eval.bag import BagTopicError, DecodedMessages
from piano_eval.evaluation import NUM_KEYS, EpisodeEvaluation, RunEvaluation
from piano_graph import topics as streams
from piano_graph.goal_message import goal_window_arrays
from piano_graph.topics import DEFAULT_NAMESPACE, END_EVENT
from piano_score.config import ScoreConfig


class OfflineEvaluationError(BagTopicError):
    """A bag that cannot be evaluated (a needed topic is missing or of the wrong type)."""


@dataclass(frozen=True)
class Topics:
    """The topic names of one graph, under its namespace (``/piano`` by default)."""

    goal: str
    keyboard: str
    episode: str

    @classmethod
    def under(cls, namespace: str = DEFAULT_NAMESPACE) -> "Topics":
        """The topics of the graph in `namespace`."""
        names = (streams.GOAL, streams.KEYBOARD, streams.EPISODE)
        return cls(*(streams.full_name(name, namespace) for name in names))

    def types(self) -> dict[str, str]:
        """The message type each topic must have."""
        return {
            self.goal: streams.TYPES[streams.GOAL],
            self.keyboard: streams.TYPES[streams.KEYBOARD],
            self.episode: streams.TYPES[streams.EPISODE],
        }


@dataclass
class EpisodeResult:
    """One evaluated episode.

    Attributes:
        episode: its number.
        report: the live evaluator's report (with ``terminated`` and ``seed`` when complete).
        complete: whether the bag holds its END event and every step it took.
        goal_frames: (T, 89) bool, the goal keys of each scored step, then the sustain pedal.
        played_frames: (T, 89) bool, the keys and pedal after acting on each scored step.
        step_key_f1: (T,) the key F1 of each step.
        step_sustain_f1: (T,) the sustain F1 of each step.
        control_timestep: seconds per step, from the keyboard states' simulated time stamps.
    """

    episode: int
    report: dict
    complete: bool
    goal_frames: np.ndarray
    played_frames: np.ndarray
    step_key_f1: np.ndarray
    step_sustain_f1: np.ndarray
    control_timestep: float

    @property
    def duration(self) -> float:
        """Seconds of the scored steps."""
        return len(self.played_frames) * self.control_timestep


@dataclass(frozen=True)
class BagEvaluation:
    """The evaluation of every episode of a bag.

    Attributes:
        bag: the bag evaluated.
        episodes: the episodes with at least one scored step: the complete ones in the order
            they ended, then the incomplete ones.
        damage: what ended the readable part of a damaged bag, None if it was read entirely.
        skipped: (episode, reason) of each episode of the bag that could not be scored.
    """

    bag: Path
    episodes: list[EpisodeResult]
    damage: str | None
    skipped: list[tuple[int, str]]

    def report(self) -> dict:
        """The JSON report: complete episodes as the live report.json, then the incomplete, then
        the skipped with their reasons."""
        return {
            "bag": str(self.bag),
            "damage": self.damage,
            "episodes": [e.report for e in self.episodes if e.complete],
            "incomplete_episodes": [e.report for e in self.episodes if not e.complete],
            "skipped_episodes": [{"episode": e, "reason": r} for e, r in self.skipped],
        }


def evaluate_bag(bag, namespace: str = DEFAULT_NAMESPACE) -> BagEvaluation:
    """Scores every episode recorded in a bag, as the live evaluator did.

    Args:
        bag: a bag directory or one of its ``.mcap`` files.
        namespace: the namespace of the recorded graph.

    Returns:
        A :class:`BagEvaluation`; a damaged bag gives that of its readable part.

    Raises:
        BagFormatError: if the path is not a ROS 2 MCAP bag.
        OfflineEvaluationError: if the bag lacks the goal or keyboard stream, a topic has the
            wrong type, or no step can be scored.
    """
    topics = Topics.under(namespace)
    finished: list[tuple[EpisodeEvaluation, dict]] = []
    skipped: list[tuple[int, str]] = []
    run = RunEvaluation(
        on_complete=lambda evaluation, report: finished.append((evaluation, report)),
        on_skip=lambda episode, reason: skipped.append((episode, reason)),
    )
    stamps: dict[int, dict[int, int]] = {}  # episode -> step -> simulated time of its state, ns
    stream = DecodedMessages(bag, topics.types())
    counts = dict.fromkeys(topics.types(), 0)
    for topic, msg in stream:
        counts[topic] += 1
        if topic == topics.goal:
            keys, sustain = goal_frame(msg)
            run.add_goal(msg.episode, msg.step, keys, sustain, msg.piece)
        elif topic == topics.keyboard:
            stamp = msg.header.stamp
            episode_stamps = stamps.setdefault(msg.episode, {})
            episode_stamps.setdefault(msg.step, stamp.sec * 1_000_000_000 + stamp.nanosec)
            run.add_keyboard(msg.episode, msg.step, msg.key_activation, msg.sustain_activation)
        elif msg.event == END_EVENT:
            run.end(msg.episode, msg.step, msg.terminated, msg.seed)
    for topic in (topics.goal, topics.keyboard):
        if counts[topic] == 0:
            raise OfflineEvaluationError(_missing(bag, topic, stream))
    results = [_result(evaluation, report, True, stamps) for evaluation, report in finished]
    for episode, evaluation in run.open.items():
        if evaluation.steps:
            results.append(_result(evaluation, evaluation.report(), False, stamps))
        else:
            skipped.append((episode, "no step of it could be scored"))
    if not results:
        raise OfflineEvaluationError(
            f"{bag}: no step could be scored (no goal of step k with the state of step k + 1)"
            + (f"; the bag is damaged: {stream.damage}" if stream.damage else "")
        )
    return BagEvaluation(Path(bag), results, stream.damage, skipped)


def goal_frame(msg) -> tuple[np.ndarray, bool]:
    """Frame 0 of a GoalWindow: the 88 goal keys and the sustain pedal of its step.

    Raises:
        OfflineEvaluationError: if the window's arrays do not fit its lookahead.
    """
    try:
        window = goal_window_arrays(msg)
    except ValueError as error:
        raise OfflineEvaluationError(f"episode {msg.episode}: {error}") from None
    return window["keys"][0], bool(window["sustain"][0])


def _missing(bag, topic: str, stream: DecodedMessages) -> str:
    reason = f"{bag}: no {topic} messages, which the evaluation needs"
    if stream.damage:
        return f"{reason} (the readable part ends early: {stream.damage})"
    return reason


def _result(
    evaluation: EpisodeEvaluation, report: dict, complete: bool, stamps: dict[int, dict[int, int]]
) -> EpisodeResult:
    steps = evaluation.steps
    return EpisodeResult(
        episode=evaluation.episode,
        report=report,
        complete=complete,
        goal_frames=np.array(evaluation.goal_frames, dtype=bool).reshape(steps, NUM_KEYS + 1),
        played_frames=np.array(evaluation.played_frames, dtype=bool).reshape(steps, NUM_KEYS + 1),
        step_key_f1=np.array(evaluation.step_key_f1),
        step_sustain_f1=np.array(evaluation.step_sustain_f1),
        control_timestep=_control_timestep(stamps.get(evaluation.episode, {}), steps),
    )


def _control_timestep(stamps: dict[int, int], steps: int) -> float:
    """Seconds per step, from the simulated time stamps of the states of the scored steps."""
    known = sorted(step for step in stamps if step <= steps)
    if len(known) < 2:
        return ScoreConfig.control_timestep  # a single state has no rate: the graph's default
    return (stamps[known[-1]] - stamps[known[0]]) / (known[-1] - known[0]) / 1e9

"""Scoring performances: goals and keyboard states joined on (episode, step).

Pairing (RoboPianist's): the key activations *after* acting on step k, i.e. the KeyboardState
of step k + 1, against frame 0 of the GoalWindow of step k. The two streams may interleave in
any order (each arrives in order, from its one publisher); steps are scored in order as soon as
both halves of a pair are there. The live evaluator node and the offline evaluation of a bag
both feed a :class:`RunEvaluation`, so they give the same numbers. The sustain pedal of an
episode whose goals never ask for it is not applicable: its report has
``sustain_applicable: false`` and no pedal numbers (``null``), and summaries say
"sustain F1 n/a".
"""

import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from piano_eval.metrics import RunningScores

NUM_KEYS = 88
GOAL, STATE = "goal", "state"
# the first step of each stream that is scored: the goal of step 0 pairs with the state of step 1
FIRST_SCORED_STEP = {GOAL: 0, STATE: 1}


class EpisodeEvaluation:
    """Scores of one episode, built step by step."""

    def __init__(self, episode: int, piece: str = ""):
        self.episode = episode
        self.piece = piece
        self.keys = RunningScores(NUM_KEYS)
        self.sustain = RunningScores(1)
        self._goals = {}
        self._played = {}
        self.next_step = 0
        self.latest_step = {GOAL: None, STATE: None}  # the latest step seen of each stream
        self.goal_frames = []
        self.played_frames = []
        self.step_key_f1 = []
        self.step_sustain_f1 = []

    def add_goal(self, step: int, keys, sustain: bool, piece: str = "") -> list:
        """Frame 0 of the goal window of `step`; returns the newly scored steps."""
        self._goals[step] = (np.asarray(keys, dtype=bool).copy(), bool(sustain))
        self.piece = piece or self.piece
        return self._drain()

    def add_keyboard(self, step: int, activation, sustain_activation: bool) -> list:
        """The KeyboardState of `step` (the keys after acting on step - 1)."""
        self._played[step] = (np.asarray(activation, dtype=bool).copy(), bool(sustain_activation))
        return self._drain()

    def _drain(self) -> list:
        scored = []
        while self.next_step in self._goals and self.next_step + 1 in self._played:
            step = self.next_step
            goal_keys, goal_sustain = self._goals.pop(step)
            played_keys, played_sustain = self._played.pop(step + 1)
            key_score = self.keys.update(goal_keys, played_keys)
            sustain_score = self.sustain.update(
                np.array([goal_sustain]), np.array([played_sustain])
            )
            self.goal_frames.append(np.append(goal_keys, goal_sustain))
            self.played_frames.append(np.append(played_keys, played_sustain))
            self.step_key_f1.append(key_score.f1)
            self.step_sustain_f1.append(sustain_score.f1)
            scored.append((step, key_score, sustain_score))
            self.next_step += 1
        # keep the state that opens the next pair
        self._played = {s: v for s, v in self._played.items() if s >= self.next_step}
        return scored

    @property
    def steps(self) -> int:
        """Steps scored so far."""
        return self.keys.frames

    def report(self) -> dict:
        """The episode's summary: P/R/F1 for keys and sustain, wrong and missed note counts.

        The sustain numbers are None, with ``sustain_applicable`` False, when no goal so far
        asked for the pedal.
        """
        if self.steps == 0:
            raise ValueError(f"episode {self.episode}: no step could be scored")
        pedal = self.sustain.applicable
        return {
            "piece": self.piece,
            "episode": self.episode,
            "steps": self.steps,
            "key_precision": self.keys.precision,
            "key_recall": self.keys.recall,
            "key_f1": self.keys.f1,
            "sustain_applicable": pedal,
            "sustain_precision": self.sustain.precision if pedal else None,
            "sustain_recall": self.sustain.recall if pedal else None,
            "sustain_f1": self.sustain.f1 if pedal else None,
            "wrong_notes": self.keys.wrong_notes,
            "missed_notes": self.keys.missed_notes,
        }

    def summary_line(self) -> str:
        """The report on one line, for logs."""
        return summary_line(self.report())


def score_text(value: float | None) -> str:
    """A score of a report as summaries print it: three decimals, or "n/a" (None)."""
    return "n/a" if value is None else f"{value:.3f}"


def summary_line(report: dict) -> str:
    """An episode's report (:meth:`EpisodeEvaluation.report`) on one line."""
    r = report
    return (
        f"episode {r['episode']} '{r['piece']}': {r['steps']} steps, key P/R/F1 "
        f"{r['key_precision']:.3f}/{r['key_recall']:.3f}/{r['key_f1']:.3f}, sustain F1 "
        f"{score_text(r['sustain_f1'])}, {r['wrong_notes']} wrong, {r['missed_notes']} missed"
    )


@dataclass(frozen=True)
class EpisodeEnd:
    """What the sim's END event says about an episode."""

    steps: int
    terminated: bool
    seed: int


class RunEvaluation:
    """Every episode of a run, each scored by its :class:`EpisodeEvaluation` and closed at its END.

    An episode closes once its END event has come and every step it took is scored (the END
    may overtake the last states); its report, with ``terminated`` and ``seed`` added, is then
    final. Later messages of a closed episode are ignored: the score node answers the final
    state with a goal that no state follows.

    An episode that cannot be reported is skipped, with the reason: one whose first goal or
    state came after the first steps (the evaluator joined late: each stream arrives in order,
    so the missing steps will not come); the unfinished episodes of a sim that another one
    replaced (a goal or state of step 0 comes again: a new sim numbers its episodes from 0
    again); and, when :meth:`give_up` says nothing more will come, one whose END came but not
    all its steps.

    Args:
        on_step: called as ``on_step(evaluation, step, key_score, sustain_score)`` for every
            scored step, once the steps scored together are all in ``evaluation``.
        on_complete: called as ``on_complete(evaluation, report)`` when an episode closes.
        on_skip: called as ``on_skip(episode, reason)`` when an episode is skipped.
    """

    def __init__(
        self,
        on_step: Callable | None = None,
        on_complete: Callable[[EpisodeEvaluation, dict], None] | None = None,
        on_skip: Callable[[int, str], None] | None = None,
    ):
        self.open: dict[int, EpisodeEvaluation] = {}
        self._on_step = on_step
        self._on_complete = on_complete
        self._on_skip = on_skip
        self._ends: dict[int, EpisodeEnd] = {}
        self._closed: set[int] = set()

    def add_goal(self, episode: int, step: int, keys, sustain: bool, piece: str = "") -> None:
        """Frame 0 of the goal window of (episode, step)."""
        evaluation = self._evaluation(episode, step, GOAL)
        if evaluation is not None:
            self._scored(evaluation, evaluation.add_goal(step, keys, sustain, piece))

    def add_keyboard(self, episode: int, step: int, activation, sustain_activation: bool) -> None:
        """The KeyboardState of (episode, step)."""
        evaluation = self._evaluation(episode, step, STATE)
        if evaluation is not None:
            self._scored(evaluation, evaluation.add_keyboard(step, activation, sustain_activation))

    def end(self, episode: int, steps: int, terminated: bool, seed: int) -> None:
        """The END event of an episode that took `steps` steps."""
        if episode not in self._closed:
            self._ends[episode] = EpisodeEnd(int(steps), bool(terminated), int(seed))
            self._close_if_complete(episode)

    def give_up(self, episode: int) -> None:
        """Nothing more of `episode` will come: if its END came and it is still open, skip it
        with the reason."""
        end = self._ends.get(episode)
        if episode in self._closed or end is None:
            return
        evaluation = self.open.get(episode)
        seen = evaluation.latest_step if evaluation is not None else {GOAL: None, STATE: None}
        if seen[GOAL] is None and seen[STATE] is None:
            reason = "no goal or state of it came (it ran before the evaluator started?)"
        elif seen[GOAL] is None:
            reason = "it ended without goals (is a score node in this graph's namespace?)"
        elif seen[STATE] is None:
            reason = "it ended without keyboard states"
        else:
            step = evaluation.next_step
            reason = (
                f"{step} of its {end.steps} steps scored: the goal of step {step} or the state "
                f"of step {step + 1} never came"
            )
        self._skip(episode, reason)

    def _evaluation(self, episode: int, step: int, stream: str) -> EpisodeEvaluation | None:
        evaluation = self.open.get(episode)
        if step == 0 and (
            episode in self._closed
            or (evaluation is not None and (evaluation.latest_step[stream] or 0) > 0)
        ):
            self._start_again()
        if episode in self._closed:
            return None
        if episode not in self.open:
            self.open[episode] = EpisodeEvaluation(episode)
        evaluation = self.open[episode]
        latest = evaluation.latest_step[stream]
        if latest is None and step > FIRST_SCORED_STEP[stream]:
            self._skip(episode, f"its start was missed: its first {stream} came at step {step}")
            return None
        evaluation.latest_step[stream] = step if latest is None else max(latest, step)
        return evaluation

    def _start_again(self) -> None:
        """A new sim: the old one's unfinished episodes are skipped, its numbers free again."""
        for episode in list(self.open):
            self._skip(episode, "unfinished when a new sim started (episode 0 came again)")
        self._closed.clear()
        self._ends.clear()

    def _skip(self, episode: int, reason: str) -> None:
        self.open.pop(episode, None)
        self._ends.pop(episode, None)
        self._closed.add(episode)
        if self._on_skip is not None:
            self._on_skip(episode, reason)

    def _scored(self, evaluation: EpisodeEvaluation, scored: list) -> None:
        if self._on_step is not None:
            for step, key_score, sustain_score in scored:
                self._on_step(evaluation, step, key_score, sustain_score)
        if scored:
            self._close_if_complete(evaluation.episode)

    def _close_if_complete(self, episode: int) -> None:
        end = self._ends.get(episode)
        evaluation = self.open.get(episode)
        if end is None or evaluation is None or evaluation.steps < end.steps:
            return
        report = {**evaluation.report(), "terminated": end.terminated, "seed": end.seed}
        del self._ends[episode], self.open[episode]
        self._closed.add(episode)
        if self._on_complete is not None:
            self._on_complete(evaluation, report)


def write_report(path, report: dict) -> None:
    """Write a report as JSON, then rename it into place: a reader never sees half a report."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(report, indent=2) + "\n")
    os.replace(tmp, path)

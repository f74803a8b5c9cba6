"""RunEvaluation: the pedal of a piece without pedal, and the episodes it cannot score."""

import json

import numpy as np

from piano_eval.evaluation import RunEvaluation, summary_line

KEYS = 88


class Run:
    """A RunEvaluation and what its callbacks told."""

    def __init__(self):
        self.reports, self.skipped = [], []
        self.evaluation = RunEvaluation(
            on_complete=lambda evaluation, report: self.reports.append(report),
            on_skip=lambda episode, reason: self.skipped.append((episode, reason)),
        )

    def play(self, episode, steps, first=0, pedal=False, pressed_pedal=False, end=True):
        """States first..steps and goals first..steps-1 of a perfect player, then the END."""
        for step in range(first, steps + 1):
            self.evaluation.add_keyboard(episode, step, self.keys(step - 1), pressed_pedal)
            if step < steps:
                self.evaluation.add_goal(episode, step, self.keys(step), pedal and step % 3 == 0)
        if end:
            self.evaluation.end(episode, steps, False, 0)

    @staticmethod
    def keys(step):
        keys = np.zeros(KEYS, bool)
        keys[40 + step % 5] = step >= 0
        return keys


def test_the_pedal_of_a_piece_without_pedal_is_not_applicable():
    run = Run()
    run.play(0, 12)  # no pedal in the goals, none pressed
    run.play(1, 12, pressed_pedal=True)  # pressed, though the piece has none
    run.play(2, 12, pedal=True)
    without, pressed, with_pedal = run.reports
    for report in (without, pressed):
        assert report["sustain_applicable"] is False
        assert (report["sustain_precision"], report["sustain_recall"]) == (None, None)
        assert report["sustain_f1"] is None and report["key_f1"] == 1.0
        assert '"sustain_f1": null' in json.dumps(report)
        assert "sustain F1 n/a, 0 wrong" in summary_line(report)
    assert with_pedal["sustain_applicable"] is True
    # asked for in 4 frames of 12, never pressed: F1 0 there, 1 in the 8 frames without
    assert with_pedal["sustain_f1"] == 8 / 12 and with_pedal["sustain_precision"] == 1.0
    assert "sustain F1 0.667" in summary_line(with_pedal)


def test_an_episode_whose_start_was_missed_is_named_and_the_next_one_reported():
    run = Run()
    run.play(0, 20, first=7)  # the evaluator joined at step 7
    run.play(1, 10)
    assert run.skipped == [(0, "its start was missed: its first state came at step 7")]
    assert [r["episode"] for r in run.reports] == [1]
    run.evaluation.add_goal(0, 19, Run.keys(19), False)  # late parts of it are ignored
    assert len(run.skipped) == 1


def test_a_new_sim_numbers_its_episodes_from_0_again():
    run = Run()
    run.play(0, 10)
    run.play(1, 10, end=False)  # the sim is stopped in episode 1
    run.play(0, 8)  # a new sim
    assert run.skipped == [(1, "unfinished when a new sim started (episode 0 came again)")]
    assert [(r["episode"], r["steps"]) for r in run.reports] == [(0, 10), (0, 8)]


def test_an_ended_episode_that_cannot_be_scored_is_given_up_with_the_reason():
    run = Run()
    run.evaluation.end(3, 10, False, 0)  # its END only (a latched event of an earlier episode)
    for step in range(11):
        run.evaluation.add_keyboard(4, step, Run.keys(step - 1), False)
    run.evaluation.end(4, 10, False, 0)
    for step in range(11):
        if step != 6:  # a state lost
            run.evaluation.add_keyboard(5, step, Run.keys(step - 1), False)
        if step < 10:
            run.evaluation.add_goal(5, step, Run.keys(step), False)
    run.evaluation.end(5, 10, False, 0)
    run.play(6, 10, end=False)
    assert run.skipped == []  # the END may overtake the last states: they may still come
    for episode in (3, 4, 5, 6):
        run.evaluation.give_up(episode)
    assert run.skipped == [
        (3, "no goal or state of it came (it ran before the evaluator started?)"),
        (4, "it ended without goals (is a score node in this graph's namespace?)"),
        (5, "5 of its 10 steps scored: the goal of step 5 or the state of step 6 never came"),
    ]  # episode 6 has not ended: it may still be playing
    assert run.reports == []

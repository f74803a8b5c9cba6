"""Golden tests of the key and pedal metrics (RoboPianist's per-frame definition)."""

import numpy as np
import pytest

from piano_eval.metrics import (
    MetricsInputError,
    RunningScores,
    is_applicable,
    micro_precision_recall_f1,
    precision_recall_f1,
)

# One frame per row, 4 keys; expected (precision, recall, f1) worked out by hand.
EDGE_CASES = {
    "both empty": ([0, 0, 0, 0], [0, 0, 0, 0], (1.0, 1.0, 1.0)),
    "truth empty, something pressed": ([0, 0, 0, 0], [0, 1, 0, 0], (0.0, 1.0, 0.0)),
    "truth non-empty, nothing pressed": ([1, 1, 0, 0], [0, 0, 0, 0], (1.0, 0.0, 0.0)),
    "2 true, 1 correct pressed": ([1, 1, 0, 0], [1, 0, 0, 0], (1.0, 0.5, 2 / 3)),
    "disjoint": ([1, 0, 0, 0], [0, 1, 0, 0], (0.0, 0.0, 0.0)),
    "perfect": ([1, 0, 1, 0], [1, 0, 1, 0], (1.0, 1.0, 1.0)),
    "one wrong extra": ([1, 0, 0, 0], [1, 1, 0, 0], (0.5, 1.0, 2 / 3)),
    "two of three, one wrong": ([1, 1, 1, 0], [0, 1, 1, 1], (2 / 3, 2 / 3, 2 / 3)),
}


@pytest.mark.parametrize("name", EDGE_CASES)
def test_single_frame_matches_the_edge_case_table(name):
    truth, pred, expected = EDGE_CASES[name]
    result = precision_recall_f1(np.array([truth], bool), np.array([pred], bool))
    assert result == pytest.approx(expected, abs=1e-15)


def test_episode_is_the_mean_of_per_frame_scores_not_f1_of_means():
    names = list(EDGE_CASES)[:4]
    truth = np.array([EDGE_CASES[n][0] for n in names], bool)
    pred = np.array([EDGE_CASES[n][1] for n in names], bool)
    precision, recall, f1 = precision_recall_f1(truth, pred)
    assert precision == pytest.approx(0.75)
    assert recall == pytest.approx(0.625)
    assert f1 == pytest.approx(5 / 12)  # F1 of the means would be 0.6818...
    assert f1 != pytest.approx(2 * precision * recall / (precision + recall))


def test_sustain_is_scored_per_frame_on_one_element():
    truth = np.array([[0], [0], [1], [1]], bool)
    pred = np.array([[0], [1], [0], [1]], bool)
    # frames: 0/0 -> 1,1,1; pressed without goal -> 0,1,0; missed -> 1,0,0; hit -> 1,1,1
    assert precision_recall_f1(truth, pred) == pytest.approx((0.75, 0.75, 0.5))


def test_micro_average_pools_counts_over_frames():
    names = list(EDGE_CASES)[:4]
    truth = np.array([EDGE_CASES[n][0] for n in names])
    pred = np.array([EDGE_CASES[n][1] for n in names])
    # tp = 1, fp = 1, fn = 3
    assert micro_precision_recall_f1(truth, pred) == pytest.approx((0.5, 0.25, 1 / 3))
    silent = np.zeros((3, 88), bool)
    assert micro_precision_recall_f1(silent, silent) == (1.0, 1.0, 1.0)


def test_activations_recorded_as_floats_are_accepted():
    truth = np.array([[1.0, 1.0, 0.0, 0.0]])
    pred = np.array([[1.0, 0.0, 0.0, 0.0]])
    assert precision_recall_f1(truth, pred) == pytest.approx((1.0, 0.5, 2 / 3))


@pytest.mark.parametrize(
    "truth, pred, message",
    [
        (np.zeros(88, bool), np.zeros(88, bool), "(T, K)"),
        (np.zeros((2, 88), bool), np.zeros((3, 88), bool), "differ in shape"),
        (np.zeros((0, 88), bool), np.zeros((0, 88), bool), "no frames"),
        (np.full((1, 4), 0.5), np.zeros((1, 4)), "only booleans"),
    ],
)
def test_bad_input_is_rejected_with_a_clear_message(truth, pred, message):
    with pytest.raises(MetricsInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        precision_recall_f1(truth, pred)


def test_running_scores_equal_the_batch_function_bit_for_bit():
    rng = np.random.default_rng(7)
    frames = 400
    truth = rng.random((frames, 88)) < 0.03
    pred = truth ^ (rng.random((frames, 88)) < 0.02)
    pred[::17] = False  # some silent frames
    truth[::23] = False  # some rests
    running = RunningScores(88)
    for t in range(frames):
        score = running.update(truth[t], pred[t])
        if t in (0, 1, 99, frames - 1):
            batch = precision_recall_f1(truth[: t + 1], pred[: t + 1])
            assert (running.precision, running.recall, running.f1) == batch
        assert score.wrong == np.count_nonzero(~truth[t] & pred[t])
    assert running.frames == frames
    assert running.wrong_notes == np.count_nonzero(~truth & pred)
    assert running.missed_notes == np.count_nonzero(truth & ~pred)


def test_running_scores_report_each_frame_and_reset():
    running = RunningScores(4)
    score = running.update([1, 1, 0, 0], [1, 0, 0, 1])
    assert (score.precision, score.recall, score.f1) == pytest.approx((0.5, 0.5, 0.5))
    assert (score.correct, score.wrong, score.missed) == (1, 1, 1)
    running.reset()
    assert running.frames == 0 and running.wrong_notes == 0
    with pytest.raises(MetricsInputError, match="no frames"):
        running.f1
    with pytest.raises(MetricsInputError, match=r"shape \(4,\)"):
        running.update([1, 0], [1, 0])


def test_a_stream_the_score_never_asks_for_is_not_applicable():
    never = np.zeros((5, 1), bool)
    once = never.copy()
    once[3] = True
    assert not is_applicable(never) and is_applicable(once)
    # its F1 would be 1 whatever the player leaves alone: no measure of the playing
    assert precision_recall_f1(never, never) == (1.0, 1.0, 1.0)
    running = RunningScores(1)
    for truth in once:
        running.update(truth, [False])
        assert running.applicable == bool(once[: running.frames].any())
    running.reset()
    assert not running.applicable
    with pytest.raises(MetricsInputError, match="booleans"):
        is_applicable([[0.5]])

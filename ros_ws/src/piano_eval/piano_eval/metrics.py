"""Key and pedal precision, recall and F1: the one definition used everywhere.

RoboPianist scores an episode frame by frame: for every control step it compares the pressed
keys with the keys of the score, computes binary precision, recall and F1 with
``zero_division=1`` (sklearn's ``precision_recall_fscore_support(average="binary")``), and reports
the mean of each over the frames. F1 is therefore the mean of the per-frame F1s, not the F1 of
the mean precision and recall. The sustain pedal is scored the same way with one element per
frame (K = 1).

Per frame, with tp, fp and fn the counts of correct, wrong and missed keys:

- precision = tp / (tp + fp), 1 when nothing is pressed;
- recall = tp / (tp + fn), 1 when the score asks for nothing;
- F1 = 2 tp / (2 tp + fp + fn), 1 when both are empty.

Means are computed with exact (correctly rounded) summation, so the incremental
:class:`RunningScores` and the batch :func:`precision_recall_f1` return bit-identical numbers.

A stream the score never asks for (the pedal of a piece without pedal, as 7 of the 9 pieces
of the repertoire) is not applicable (:func:`is_applicable`): its F1 would be 1 for any player
that leaves it alone, which says nothing about the playing. Reports give no number for it.
"""

import math
from dataclasses import dataclass

import numpy as np


class MetricsInputError(ValueError):
    """Raised when the arrays given to a metric are not valid key or pedal frames."""


@dataclass(frozen=True)
class FrameScore:
    """Score of one frame: precision, recall, F1 and the counts they come from."""

    precision: float
    recall: float
    f1: float
    correct: int
    wrong: int
    missed: int


def precision_recall_f1(truth, pred) -> tuple[float, float, float]:
    """Mean per-frame precision, recall and F1, exactly as RoboPianist's evaluation.

    Args:
        truth: (T, K) boolean array, the keys (or K = 1 sustain) the score asks for per frame.
        pred: (T, K) boolean array, the keys (or sustain) actually pressed per frame.

    Returns:
        (precision, recall, f1), each the mean over the T frames of the per-frame value.

    Raises:
        MetricsInputError: if the arrays are not 2-D boolean (0/1) arrays of the same shape
            with at least one frame.
    """
    tp, fp, fn = _frame_counts(truth, pred)
    precision, recall, f1 = _frame_ratios(tp, fp, fn)
    frames = len(tp)
    return (
        math.fsum(precision.tolist()) / frames,
        math.fsum(recall.tolist()) / frames,
        math.fsum(f1.tolist()) / frames,
    )


def is_applicable(truth) -> bool:
    """Whether a stream is scored: the score asks for it in at least one of the (T, K) frames.

    Raises:
        MetricsInputError: if ``truth`` is not a 2-D boolean (0/1) array.
    """
    return bool(_as_frames(truth, "truth").any())


def micro_precision_recall_f1(truth, pred) -> tuple[float, float, float]:
    """Micro-averaged precision, recall and F1: counts pooled over all frames first.

    This is not RoboPianist's metric (see :func:`precision_recall_f1`); it weights every key
    press equally instead of every frame, so busy passages count more than sparse ones. The
    zero-division convention is the same (1 when the denominator is empty).

    Args:
        truth: (T, K) boolean array of the keys the score asks for per frame.
        pred: (T, K) boolean array of the keys pressed per frame.

    Returns:
        (precision, recall, f1) of the pooled counts.

    Raises:
        MetricsInputError: as :func:`precision_recall_f1`.
    """
    tp, fp, fn = (np.array([int(c.sum())]) for c in _frame_counts(truth, pred))
    precision, recall, f1 = _frame_ratios(tp, fp, fn)
    return float(precision[0]), float(recall[0]), float(f1[0])


class RunningScores:
    """Incremental per-frame scores for a live evaluator.

    After the same frames, :attr:`precision`, :attr:`recall` and :attr:`f1` equal
    :func:`precision_recall_f1` of the stacked frames bit for bit.

    Args:
        num_keys: K, the number of elements per frame (88 for keys, 1 for the sustain pedal).
    """

    def __init__(self, num_keys: int):
        if num_keys < 1:
            raise MetricsInputError(f"num_keys must be at least 1, got {num_keys}")
        self.num_keys = num_keys
        self.reset()

    def reset(self) -> None:
        """Forgets all frames (call at the start of an episode)."""
        self.frames = 0
        self.asked_frames = 0  # frames in which the truth asks for something
        self.wrong_notes = 0
        self.missed_notes = 0
        self._sums = (_ExactSum(), _ExactSum(), _ExactSum())

    def update(self, truth, pred) -> FrameScore:
        """Adds one frame and returns its score.

        Args:
            truth: (K,) boolean array, the keys the score asks for in this frame.
            pred: (K,) boolean array, the keys pressed in this frame.

        Raises:
            MetricsInputError: if either is not a (K,) boolean (0/1) array.
        """
        truth, pred = np.asarray(truth), np.asarray(pred)
        if truth.shape != (self.num_keys,) or pred.shape != (self.num_keys,):
            raise MetricsInputError(
                f"a frame must have shape ({self.num_keys},), got truth {truth.shape} "
                f"and pred {pred.shape}"
            )
        tp, fp, fn = _frame_counts(truth[None], pred[None])
        ratios = _frame_ratios(tp, fp, fn)
        score = FrameScore(*(float(r[0]) for r in ratios), int(tp[0]), int(fp[0]), int(fn[0]))
        for total, value in zip(self._sums, (score.precision, score.recall, score.f1)):
            total.add(value)
        self.frames += 1
        self.asked_frames += bool(truth.any())
        self.wrong_notes += score.wrong
        self.missed_notes += score.missed
        return score

    @property
    def applicable(self) -> bool:
        """Whether the truth asked for anything so far (:func:`is_applicable`)."""
        return self.asked_frames > 0

    @property
    def precision(self) -> float:
        """Mean per-frame precision so far."""
        return self._mean(0)

    @property
    def recall(self) -> float:
        """Mean per-frame recall so far."""
        return self._mean(1)

    @property
    def f1(self) -> float:
        """Mean per-frame F1 so far."""
        return self._mean(2)

    def _mean(self, index: int) -> float:
        if self.frames == 0:
            raise MetricsInputError("no frames to evaluate")
        return self._sums[index].value() / self.frames


def _frame_counts(truth, pred) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    truth, pred = _as_frames(truth, "truth"), _as_frames(pred, "pred")
    if truth.shape != pred.shape:
        raise MetricsInputError(f"truth {truth.shape} and pred {pred.shape} differ in shape")
    if truth.shape[0] == 0:
        raise MetricsInputError("no frames to evaluate")
    tp = np.count_nonzero(truth & pred, axis=1)
    fp = np.count_nonzero(~truth & pred, axis=1)
    fn = np.count_nonzero(truth & ~pred, axis=1)
    return tp, fp, fn


def _as_frames(frames, name: str) -> np.ndarray:
    array = np.asarray(frames)
    if array.ndim != 2:
        raise MetricsInputError(f"{name} must be a (T, K) array, got shape {array.shape}")
    if array.dtype == bool:
        return array
    if array.size and not np.isin(array, (0, 1)).all():
        raise MetricsInputError(f"{name} must hold only booleans (0 or 1)")
    return array.astype(bool)


def _frame_ratios(tp, fp, fn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame ratios with sklearn's zero_division=1: an empty denominator scores 1."""
    tp, fp, fn = (np.asarray(c, dtype=np.float64) for c in (tp, fp, fn))
    return (
        _divide(tp, tp + fp),
        _divide(tp, tp + fn),
        _divide(2.0 * tp, 2.0 * tp + fp + fn),
    )


def _divide(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    empty = denominator == 0
    return np.where(empty, 1.0, numerator / np.where(empty, 1.0, denominator))


class _ExactSum:
    """Running sum with no rounding error (Shewchuk's partials, as ``math.fsum`` keeps)."""

    def __init__(self):
        self._partials: list[float] = []

    def add(self, x: float) -> None:
        kept = 0
        for y in self._partials:
            if abs(x) < abs(y):
                x, y = y, x
            high = x + y
            low = y - (high - x)
            if low:
                self._partials[kept] = low
                kept += 1
            x = high
        del self._partials[kept:]
        self._partials.append(x)

    def value(self) -> float:
        return math.fsum(self._partials)

"""An episode's scores, from what it played, with the project's one metric."""

import numpy as np
import pytest

from piano_eval.episodes import Episode


def test_an_episode_scores_its_keys_and_pedal_frame_by_frame():
    goal_keys = np.zeros((2, 88), bool)
    played_keys = np.zeros((2, 88), bool)
    goal_keys[0, 40] = True
    played_keys[0, [40, 41]] = True  # one right, one wrong; frame 1 silent as asked
    episode = Episode(
        key_activation=played_keys,
        sustain_activation=np.array([True, True]),
        goal_keys=goal_keys,
        goal_sustain=np.array([True, False]),  # the pedal is held a frame too long
    )
    assert len(episode) == 2
    assert episode.key_scores == pytest.approx((0.75, 1.0, 5 / 6))
    assert episode.sustain_scores == pytest.approx((0.5, 1.0, 0.5))
    assert episode.scores() == pytest.approx(
        {
            "key_precision": 0.75,
            "key_recall": 1.0,
            "key_f1": 5 / 6,
            "sustain_precision": 0.5,
            "sustain_recall": 1.0,
            "sustain_f1": 0.5,
        }
    )


def test_the_pedal_of_a_piece_without_pedal_is_not_applicable_not_perfect():
    episode = Episode(
        key_activation=np.zeros((3, 88), bool),
        sustain_activation=np.zeros(3, bool),
        goal_keys=np.zeros((3, 88), bool),
        goal_sustain=np.zeros(3, bool),
    )
    assert episode.sustain_scores is None
    scores = episode.scores()
    assert [scores[f"sustain_{name}"] for name in ("precision", "recall", "f1")] == [None] * 3
    assert scores["key_f1"] == 1.0  # silence asked, silence played

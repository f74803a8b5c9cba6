"""The generated etudes: seeded, inside each hand's range, of bounded length, fingerable."""

import pytest

from piano_score.etudes import (
    ETUDE_KINDS,
    HAND_RANGES,
    MAX_SECONDS,
    MIN_GAP,
    MIN_SECONDS,
    SECONDS_PER_NOTE,
    etude,
    etudes,
)
from piano_score.notes import LEFT, RIGHT, ScoreError

SEEDS = range(60)


@pytest.mark.parametrize("kind", ETUDE_KINDS)
def test_the_same_seed_gives_the_same_etude_and_another_seed_another(kind):
    assert etude(kind, 7) == etude(kind, 7)
    assert len({etude(kind, seed).notes for seed in range(10)}) == 10


@pytest.mark.parametrize("kind", ETUDE_KINDS)
def test_etudes_stay_in_each_hands_range_with_the_left_hand_below(kind):
    hands_seen = set()
    for seed in SEEDS:
        score = etude(kind, seed)
        by_hand = {
            hand: [n.pitch for n in score.notes if n.hand == hand] for hand in (RIGHT, LEFT)
        }
        assert all(n.hand in (RIGHT, LEFT) and n.finger == -1 for n in score.notes)
        for hand, pitches in by_hand.items():
            low, high = HAND_RANGES[hand]
            assert all(low <= p <= high for p in pitches), (score.name, hand)
        if by_hand[RIGHT] and by_hand[LEFT]:
            assert max(by_hand[LEFT]) + MIN_GAP <= min(by_hand[RIGHT]), score.name
        hands_seen.add(tuple(hand for hand, pitches in by_hand.items() if pitches))
    assert hands_seen == {(RIGHT,), (LEFT,), (RIGHT, LEFT)}  # each hand alone, and both


@pytest.mark.parametrize("kind", ETUDE_KINDS)
def test_etudes_last_five_to_fifteen_seconds_at_their_kinds_tempo(kind):
    low, high = SECONDS_PER_NOTE[kind]
    registers = set()
    for seed in SEEDS:
        score = etude(kind, seed)
        assert MIN_SECONDS <= score.duration <= MAX_SECONDS, score.name
        shortest = min(n.offset - n.onset for n in score.notes)
        assert low - 1e-9 <= shortest <= high + 1e-9, score.name
        registers.add(score.pitch_range[0] // 12)
    assert len(registers) >= 3  # spread across the keyboard, not one register


@pytest.mark.parametrize("kind", ETUDE_KINDS)
def test_the_fingering_planner_fingers_every_note_of_an_etude(kind):
    for seed in range(20):
        fingering = etude(kind, seed).with_fingering("annotated")
        assert fingering.source == "planned"
        assert fingering.unreachable == ()
        assert all(n.finger >= 0 for n in fingering.score.notes)


def test_a_set_of_etudes_takes_the_kinds_in_turn_and_each_name_gives_it_back():
    pieces = etudes(3, 12)
    assert pieces == etudes(3, 12) and pieces != etudes(4, 12)
    for i, score in enumerate(pieces):
        _, kind_and_seed = score.name.split("_", 1)
        kind, seed = kind_and_seed.rsplit("_", 1)
        assert kind == ETUDE_KINDS[i % len(ETUDE_KINDS)]
        assert etude(kind, int(seed)) == score


def test_bad_kinds_seeds_and_counts_are_refused():
    with pytest.raises(ScoreError, match="unknown etude kind 'waltz'"):
        etude("waltz", 0)
    with pytest.raises(ScoreError, match="non-negative integer"):
        etude("scale", -1)
    with pytest.raises(ScoreError, match="count must be >= 0"):
        etudes(0, -1)

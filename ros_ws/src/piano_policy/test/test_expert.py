"""The scripted expert: its plan of presses, what it plays in the real environment, and its
forearm search."""

import subprocess
import sys

import numpy as np
import pytest

from piano_eval.metrics import precision_recall_f1
from piano_policy.expert import Expert, ExpertConfig, ExpertError, finger_presses, play_episode
from piano_policy.forearm_search import ForearmSearch, SearchConfig
from piano_score.music import load_score
from piano_score.trajectory import NUM_KEYS, NoteTrajectory
from piano_sim.env import make_env
from piano_sim.piano import IS_BLACK_KEY, KEY_HALF_SIZE, KEY_POSITIONS

A2, E3, A3, C4, D4_SHARP, F5, G5 = 24, 31, 36, 39, 42, 56, 58


def trajectory(num_frames, notes, sustain=()):
    """Notes (key, finger, onset, offset) in frames; ``sustain`` the frames of the pedal."""
    keys = np.zeros((num_frames, NUM_KEYS), bool)
    fingers = np.full((num_frames, NUM_KEYS), -1, np.int8)
    for key, finger, onset, offset in notes:
        keys[onset:offset, key] = True
        fingers[onset:offset, key] = finger
    pedal = np.zeros(num_frames, bool)
    pedal[list(sustain)] = True
    return NoteTrajectory(keys=keys, sustain=pedal, key_fingers=fingers, name="test")


def play(piece):
    env = make_env(piece, seed=0)
    return play_episode(env, Expert(piece, env.physics), seed=0)


@pytest.mark.parametrize(
    "key, finger",
    [(53, 1), (54, 2), (32, 5), (29, 8)],
    ids=["right index, white key", "right middle, black key", "left thumb", "left ring"],
)
def test_a_single_note_is_played_exactly_at_its_frames(key, finger):
    episode = play(trajectory(40, [(key, finger, 10, 30)]))
    expected = np.zeros((40, NUM_KEYS), bool)
    expected[10:30, key] = True
    assert np.array_equal(episode.goal_keys, expected)
    assert np.array_equal(episode.key_activation, expected)


@pytest.mark.parametrize(
    "notes",
    [[(53, 1, 10, 20), (53, 1, 21, 30)], [(53, 1, 10, 20), (55, 2, 20, 30)]],
    ids=["repeated with one frame between", "legato to the next finger"],
)
def test_note_successions_are_played_exactly(notes):
    episode = play(trajectory(40, notes))
    assert np.array_equal(episode.key_activation, episode.goal_keys)


def test_the_pedal_follows_the_score():
    episode = play(trajectory(20, [(53, 1, 5, 15)], sustain=range(3, 12)))
    assert np.array_equal(episode.sustain_activation, episode.goal_sustain)
    assert episode.sustain_activation[3:12].all() and episode.sustain_activation.sum() == 9


def test_twinkle_is_played_well():
    episode = play(load_score("twinkle").trajectory())
    precision, recall, f1 = precision_recall_f1(episode.goal_keys, episode.key_activation)
    # What limits it: the first note is due before the hand can get there from its rest
    # place, and the thumb presses late or weakly now and then.
    assert precision > 0.97 and f1 > 0.9, (precision, recall, f1)


def test_the_forearm_keeps_a_pressing_thumb_s_white_key_its_inset_away():
    piece = load_score("d_major_scale_two_hands").trajectory()
    physics = make_env(piece, seed=0).physics

    def insets(inset):
        plan = Expert(piece, physics, ExpertConfig(thumb_inset=inset)).plan
        found = []
        for hand, thumb, side in ((0, 0, 1.0), (1, 5, -1.0)):  # right thumb towards +y
            key = plan.key[:, thumb]
            white = (plan.state[:, thumb] == 2) & (key >= 0) & ~IS_BLACK_KEY[np.maximum(key, 0)]
            forearm_line = plan.forearm_expected[1:, hand, 0][white]
            found.append((KEY_POSITIONS[key[white], 1] - forearm_line) * side)
        return np.concatenate(found)

    # the forearm servo plan lags its anchors by a little
    assert insets(0.09).min() > 0.088
    assert insets(0.0).min() < 0.082


def test_two_thumbs_on_neighbouring_keys_keep_their_hands_where_they_press():
    # Fur Elise's opening bars: the left thumb's A3, then the right thumb's C4, a minor third
    # apart; the resting fingers are far away on the outer sides of the hands.
    piece = trajectory(40, [(A3, 5, 10, 20), (C4, 0, 14, 24)])
    plan = Expert(piece, make_env(piece, seed=0).physics).plan
    for hand, thumb, side, key in ((0, 0, 1.0, C4), (1, 5, -1.0, A3)):
        pressing = plan.state[:, thumb] == 2
        inset = (KEY_POSITIONS[key, 1] - plan.forearm_expected[1:, hand, 0][pressing]) * side
        assert inset[:-1].min() > 0.088, (hand, inset)  # the last press step lifts already
    episode = play(piece)
    assert np.array_equal(episode.key_activation, episode.goal_keys)


def first_steps(piece, steps, **config):
    """The expert of ``config`` plays ``steps`` steps of ``piece``: it and the environment."""
    env = make_env(piece, seed=0)
    env.reset(seed=0)
    expert = Expert(piece, env.physics, ExpertConfig(**config))
    for step in range(steps):
        command = expert.act(step, env.physics.joint_positions)
        env.step_command(command)
    return expert, env


def test_the_hand_joints_are_commanded_past_their_solution_to_get_there_in_a_step():
    # a right ring finger note at once: the hand moves off its rest place in the first step
    piece = trajectory(20, [(F5, 3, 3, 10)])
    runs = {}
    for overshoot in (1.0, 1.3):
        expert, env = first_steps(piece, 0, servo_overshoot=overshoot)
        ik = expert.hands[0]
        before = ik.actuator_coordinates(env.physics.joint_positions)
        command = expert.act(0, env.physics.joint_positions)
        env.step_command(command)
        after = ik.actuator_coordinates(env.physics.joint_positions)
        runs[overshoot] = (before, command[ik.command_indices], after)
    names = expert.hands[0].actuator_names
    (before, solution, plain), (_, command, after) = runs[1.0], runs[1.3]
    thumb_or_forearm = np.array(["THJ" in name or "forearm" in name for name in names])
    assert np.array_equal(command[thumb_or_forearm], solution[thumb_or_forearm])
    overshot = before + 1.3 * (solution - before)
    within = (overshot > expert.hands[0].lower) & (overshot < expert.hands[0].upper)
    moving = ~thumb_or_forearm & (np.abs(solution - before) > 0.05) & within
    assert moving.sum() >= 3, names
    np.testing.assert_allclose(command[moving], overshot[moving])
    # the servos cover about 60% of their way in a step: past the solution, most of it
    left_plain = np.abs(solution - plain)[moving].sum()
    left = np.abs(solution - after)[moving].sum()
    assert left < 0.6 * left_plain, (left, left_plain)


def test_a_touching_fingertip_is_aimed_below_its_touch_target_and_does_not_press_early():
    # the right index touches its key at step 9 (touch_lead 1) and pushes from the onset at 10
    piece = trajectory(30, [(53, 1, 10, 30)])
    heights = {}
    for overshoot in (0.0, 0.6):
        expert, env = first_steps(piece, 9, touch_overshoot=overshoot)
        assert expert.plan.touch[9, 1] and not expert.plan.touch[8, 1]
        command = expert.act(9, env.physics.joint_positions)
        _, _, _, _, info = env.step_command(command)
        assert not info["key_activation"][53]
        heights[overshoot] = env.physics.fingertip_positions[1, 2]
    key_top = KEY_POSITIONS[53, 2] + KEY_HALF_SIZE[53, 2]
    # it ends the step 2 mm above its key's top instead of 12 mm, the key still up
    assert heights[0.6] < min(heights[0.0] - 0.005, key_top + 0.004), (heights, key_top)


def test_presses_lead_the_onset_and_leave_a_released_step_between_repeats():
    config = ExpertConfig(touch_lead=1, press_lead=0, release_lead=0)
    presses = finger_presses(trajectory(30, [(53, 1, 5, 10), (53, 1, 11, 20)]), config)
    first, second = presses[1]
    assert (first.key, first.start, first.push, first.end) == (53, 4, 5, 10)
    # the repeat's touch would start at the first note's last step: it waits one step
    assert (second.start, second.push, second.end) == (11, 11, 20)
    assert all(not finger for index, finger in enumerate(presses) if index != 1)


def test_the_thumb_has_its_own_leads():
    config = ExpertConfig(thumb_touch_lead=3, thumb_press_lead=2)
    (press,) = finger_presses(trajectory(30, [(C4, 0, 10, 20)]), config)[0]
    assert (press.start, press.push, press.end) == (7, 8, 20)


def test_the_fingering_is_required():
    unfingered = NoteTrajectory(keys=np.ones((5, NUM_KEYS), bool), sustain=np.zeros(5, bool))
    with pytest.raises(ExpertError, match="no fingering"):
        finger_presses(unfingered, ExpertConfig())
    partly = trajectory(10, [(53, 1, 0, 5)])
    partly.keys[2, 60] = True  # a note without a finger
    with pytest.raises(ExpertError, match="key 60 at frame 2 has no finger"):
        finger_presses(partly, ExpertConfig())


def test_act_is_deterministic_and_checks_its_input():
    piece = trajectory(12, [(D4_SHARP, 1, 2, 10), (G5, 3, 4, 8)])
    env = make_env(piece, seed=0)
    env.reset(seed=0)
    first, second = Expert(piece, env.physics), Expert(piece, env.physics)
    positions = env.physics.joint_positions.copy()
    command = first.act(3, positions)
    assert command.shape == (len(env.physics.actuator_names),)
    assert np.array_equal(command, second.act(3, positions))
    assert np.array_equal(command, first.act(3, positions))
    low, high = env.physics.ctrl_range.T
    assert np.all(command >= low) and np.all(command <= high)
    with pytest.raises(ExpertError, match="joint positions"):
        first.act(0, positions[:-1])
    with pytest.raises(ExpertError, match="step"):
        first.act(-1, positions)
    assert first.act(100, positions).shape == command.shape  # past the end: lifted, waiting


def test_the_reduced_action_space_is_played_too():
    piece = trajectory(30, [(F5, 1, 8, 20)])
    env = make_env(piece, seed=0, reduced_action_space=True)
    episode = play_episode(env, Expert(piece, env.physics), seed=0)
    assert len(env.physics.actuator_names) == 39
    assert episode.key_activation[10:20, F5].all()
    assert not episode.key_activation[:, np.arange(NUM_KEYS) != F5].any()


def test_config_values_are_checked():
    with pytest.raises(ExpertError, match="press_lead"):
        ExpertConfig(press_lead=-1)
    with pytest.raises(ExpertError, match="thumb_force"):
        ExpertConfig(thumb_force=-1.0)


def test_forearm_offsets_shift_the_commands_and_the_predicted_forearm():
    piece = trajectory(20, [(A3, 5, 5, 12)])
    expert = Expert(piece, make_env(piece, seed=0).physics)
    first = expert.plan
    expert.shift_forearms(np.zeros((21, 2)))
    np.testing.assert_array_equal(expert.plan.forearm_command, first.forearm_command)
    np.testing.assert_array_equal(expert.plan.forearm_expected, first.forearm_expected)
    offsets = np.zeros((21, 2))
    offsets[8:, 1] = 0.01  # the left forearm, from step 8 on
    expert.shift_forearms(offsets)
    shift = expert.plan.forearm_command - first.forearm_command
    np.testing.assert_allclose(shift[:, :, 0], offsets, atol=1e-15)
    assert not shift[:, :, 1].any()
    moved = expert.plan.forearm_expected[:, 1, 0] - first.forearm_expected[:, 1, 0]
    assert not moved[:9].any() and (moved[9:] > 0).all() and moved[-1] == pytest.approx(0.01, 0.05)
    np.testing.assert_array_equal(expert.plan.targets, first.targets)
    with pytest.raises(ExpertError, match="forearm offsets"):
        expert.shift_forearms(np.zeros((20, 2)))


def test_the_search_predicts_its_windows_exactly_and_plays_a_leap_better_than_the_plan():
    # Fur Elise's left-hand figure A2-E3-A3 (little, index, thumb), then A2 again: an octave
    # where the hand spans about 10 cm.
    piece = trajectory(24, [(A2, 9, 8, 11), (E3, 6, 11, 14), (A3, 5, 13, 16), (A2, 9, 17, 20)])
    env = make_env(piece, seed=0)
    plain = play_episode(env, Expert(piece, env.physics), seed=0)
    search = ForearmSearch(
        Expert(piece, env.physics), env.physics, SearchConfig(window=5, extra=0, samples=4)
    )
    searched = play_episode(env, search, seed=0)
    assert [start for start, _, _ in search.scores] == [0, 5, 10, 15, 20]
    for start, planned, chosen in search.scores:
        assert chosen >= planned
        # what the copy of the scene predicted is what the played scene then did
        window = slice(start, start + 5)
        played = precision_recall_f1(searched.goal_keys[window], searched.key_activation[window])[
            2
        ]
        assert played == chosen, (start, played, chosen)
    assert any(chosen > planned for _, planned, chosen in search.scores)
    assert (
        precision_recall_f1(searched.goal_keys, searched.key_activation)[2]
        > precision_recall_f1(plain.goal_keys, plain.key_activation)[2]
    )
    assert search.offsets[15:20].any() and not search.offsets[20:].any()


def test_search_config_values_are_checked():
    for values in ({"window": 0}, {"samples": 0}, {"iterations": 0}, {"extra": -1}):
        with pytest.raises(ExpertError):
            SearchConfig(**values)


def test_the_expert_modules_import_without_rclpy(subprocess_env):
    code = (
        "import sys, piano_policy.expert, piano_policy.ik, piano_policy.forearm\n"
        "import piano_policy.forearm_search\n"
        "print(any(m.split('.')[0] == 'rclpy' for m in sys.modules))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], env=subprocess_env, capture_output=True, text=True
    )
    assert result.stdout == "False\n" and result.stderr == "", result.stderr

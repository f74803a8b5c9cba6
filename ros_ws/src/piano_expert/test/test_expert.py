"""The scripted expert: its plan of presses, what it plays in the real environment, and its
forearm search."""

import mido
import numpy as np
import pytest

from piano_eval.episodes import play_episode
from piano_eval.metrics import precision_recall_f1
from piano_expert.config import ExpertConfig
from piano_expert.errors import ExpertError
from piano_expert.expert import Expert
from piano_expert.forearm_search import ForearmSearch, SearchConfig
from piano_expert.ik import IKConfig
from piano_expert.planning import SkippedNote, describe_skipped, finger_presses
from piano_score.music import load_score
from piano_score.trajectory import NUM_KEYS, NoteTrajectory
from piano_sim.env import make_env
from piano_sim.piano import IS_BLACK_KEY, KEY_HALF_SIZE, KEY_POSITIONS

A2, E3, A3, C4, D4_SHARP, F5, G5 = 24, 31, 36, 39, 42, 56, 58


def trajectory(num_frames, notes, sustain=()):
    """Notes (key, finger, onset, offset) in frames, finger -1 for none; ``sustain`` the frames
    of the pedal."""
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
    precision, recall, f1 = episode.key_scores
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
    presses, skipped = finger_presses(trajectory(30, [(53, 1, 5, 10), (53, 1, 11, 20)]), config)
    assert skipped == []
    first, second = presses[1]
    assert (first.key, first.start, first.push, first.end) == (53, 4, 5, 10)
    # the repeat's touch would start at the first note's last step: it waits one step
    assert (second.start, second.push, second.end) == (11, 11, 20)
    assert all(not finger for index, finger in enumerate(presses) if index != 1)


def test_the_thumb_has_its_own_leads():
    config = ExpertConfig(thumb_touch_lead=3, thumb_press_lead=2)
    (press,) = finger_presses(trajectory(30, [(C4, 0, 10, 20)]), config)[0][0]
    assert (press.start, press.push, press.end) == (7, 8, 20)


def test_the_fingering_is_required():
    unfingered = NoteTrajectory(keys=np.ones((5, NUM_KEYS), bool), sustain=np.zeros(5, bool))
    with pytest.raises(ExpertError, match="no fingering"):
        finger_presses(unfingered, ExpertConfig())


def test_a_note_without_a_finger_is_skipped_reported_and_the_rest_played():
    # the right index's F5, the unfingered G5 over it, then the right middle finger's A5: the
    # last note's key only changes its finger halfway, its unfingered half is skipped alone
    A5 = 60
    piece = trajectory(40, [(F5, 1, 5, 15), (G5, -1, 8, 20), (A5, 2, 22, 28), (A5, -1, 28, 32)])
    env = make_env(piece, seed=0)
    expert = Expert(piece, env.physics)
    assert expert.skipped_notes == [
        SkippedNote(G5, 8, 20, "no finger"),
        SkippedNote(A5, 28, 32, "no finger"),
    ]
    assert [[(p.key, p.end) for p in presses] for presses in expert.presses[1:3]] == [
        [(F5, 15)],
        [(A5, 28)],
    ]
    assert describe_skipped(expert.skipped_notes) == (
        "2 notes skipped (no finger): key 58 (G5) frames 8-19, key 60 (A5) frames 28-31"
    )
    episode = play_episode(env, expert, seed=0)
    played = np.zeros((40, NUM_KEYS), bool)
    played[5:15, F5] = played[22:28, A5] = True
    assert np.array_equal(episode.key_activation, played)
    assert describe_skipped([]) == "no note skipped"


def write_midi_with_mido(path):
    """A type-1 file as other programs write it (a tempo track, note-offs as note_on velocity
    0, running status), beats of 0.5 s: a rest, C4 D4 E4, a rest, C4 with F5, a chord wider
    than the right hand's span, a rest, E4."""
    midi = mido.MidiFile(type=1, ticks_per_beat=480)
    tempo = mido.MidiTrack(
        [
            mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(120)),
            mido.MetaMessage("end_of_track"),
        ]
    )
    events = []  # (tick, velocity, pitch): note-offs sort before note-ons of the same tick
    for beat, pitches in enumerate([[], [60], [62], [64], [], [60, 77], [], [64]]):
        for pitch in pitches:
            events += [(beat * 480, 70, pitch), ((beat + 1) * 480, 0, pitch)]
    piano = mido.MidiTrack([mido.Message("program_change", program=0)])
    now = 0
    for tick, velocity, pitch in sorted(events):
        piano.append(mido.Message("note_on", note=pitch, velocity=velocity, time=tick - now))
        now = tick
    piano.append(mido.MetaMessage("end_of_track"))
    midi.tracks += [tempo, piano]
    midi.save(path)


def test_a_midi_file_with_a_note_no_finger_reaches_is_played_without_it(tmp_path):
    write_midi_with_mido(tmp_path / "wide_chord.mid")
    piece = load_score(tmp_path / "wide_chord.mid").trajectory()
    env = make_env(piece, seed=0)
    expert = Expert(piece, env.physics)
    (skipped,) = expert.skipped_notes
    assert (skipped.key, skipped.onset, skipped.reason) == (60 - 21, 50, "no finger")  # C4
    assert piece.keys[skipped.onset : skipped.offset, skipped.key].all()
    episode = play_episode(env, expert, seed=0)
    fingered = episode.goal_keys & (piece.key_fingers[: len(episode)] >= 0)
    _, recall, f1 = precision_recall_f1(fingered, episode.key_activation)
    assert recall > 0.9 and f1 > 0.9, (recall, f1)
    assert not episode.key_activation[skipped.onset : skipped.offset, skipped.key].any()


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


@pytest.mark.parametrize(
    "values, message",
    [
        ({"press_lead": -1}, "press_lead must be >= 0"),
        ({"thumb_force": -1.0}, "thumb_force must be >= 0"),
        ({"approach_frames": 1.5}, "approach_frames must be a whole number"),
        ({"hover_height": float("nan")}, "hover_height must be finite"),
        ({"offline_solves": 0}, "offline_solves must be > 0"),
        ({"finger_share": 1.5}, "finger_share must be in"),
        ({"anchor_weights": (0.0, 1.0, 2.0)}, "anchor_weights must be 4"),
        ({"descend_tolerance": (0.009, -0.003)}, "descend_tolerance must be 2"),
        ({"rest_x_range": ((0.07, -0.04), (0.045, 0.07))}, "rest_x_range must be two"),
        ({"seed_posture": (("WRJ9", 0.3),)}, "seed_posture names unknown joints"),
        ({"seed_posture": (("WRJ1", 0.3), ("WRJ1", 0.2))}, "seed_posture names a joint twice"),
    ],
)
def test_config_values_are_checked(values, message):
    with pytest.raises(ExpertError, match=message):
        ExpertConfig(**values)


# A value of each setting unlike its default, and how far it shows (plan, or the commands).
CHANGED_SETTINGS = {
    "press_depth": 0.0, "thumb_press_depth": 0.0, "push_depth": 0.0, "finger_force": 0.0,
    "thumb_force": 0.0, "approach_frames": 1, "touch_lead": 0, "thumb_touch_lead": 0,
    "press_lead": 1, "thumb_press_lead": 0, "release_lead": 1, "hover_height": 0.03,
    "thumb_hover_height": 0.03, "rest_height": 0.03, "release_lift": 0.02,
    "black_press_length": 0.03, "black_edge_margin": 0.01, "white_press_margin": 0.02,
    "thumb_edge_margin": 0.01, "finger_share": 0.5, "key_y_slack": 0.003,
    "rest_y_slack": (0.01, 0.01), "rest_x_range": ((0.0, 0.07), (0.05, 0.07)),
    "hover_z_slack": 0.0, "rest_z_slack": 0.0, "knuckle_clearance": 0.02, "knuckle_room": 0.05,
    "knuckle_weight": 0.1, "descend_tolerance": (0.0, 0.0), "stay_tolerance": (0.0, 0.0),
    "along_tolerance": 0.0, "move_tolerance": 0.5, "down_height": 0.1, "lift_clearance": 0.1,
    "max_aim_correction": 0.0, "push_axis_weights": (1.0, 1.0, 1.0), "touch_overshoot": 0.0,
    "servo_overshoot": 1.0, "thumb_descent": 0.001, "aim_feedback": 0.0,
    "seed_posture": (("WRJ1", 0.0),), "nominal_slack": (0.01, 0.01, 0.01), "posture_weight": 0.01,
    "wrist_yaw_posture_weight": 0.001, "forearm_depth_posture_weight": 0.1, "offline_solves": 1,
    "anchor_weights": (0.0, 0.0, 1.0, 1.0), "tip_weights": (1.0, 1.0, 1.0, 1.0),
    "forearm_depth": 0.01, "forearm_horizon": 5, "forearm_regulariser": 1.0,
    "forearm_feedback": 0.0, "thumb_inset": 0.0, "hand_clearance": 0.2,
}  # fmt: skip


def commands_of(piece, env, config):
    """The expert of ``config``: its plan, and its commands of a whole episode of ``env``."""
    expert = Expert(piece, env.physics, config)
    env.reset(seed=0)
    commands = []
    for step in range(len(expert)):
        commands.append(expert.act(step, env.physics.joint_positions))
        env.step_command(commands[-1])
    return expert.plan, np.array(commands)


def test_every_setting_but_the_ik_s_changes_what_the_expert_does():
    from dataclasses import fields

    # both hands' thumbs close together on a black and a white key, then a leap
    piece = trajectory(16, [(A3, 5, 3, 9), (D4_SHARP, 1, 2, 8), (C4, 0, 9, 13), (G5, 3, 10, 15)])
    env = make_env(piece, seed=0)
    quick = IKConfig(iterations=3)  # which settings are used is asked, not how well it plays
    default_plan, default_commands = commands_of(piece, env, ExpertConfig(ik=quick))
    assert set(CHANGED_SETTINGS) == {f.name for f in fields(ExpertConfig)} - {"ik"}
    unchanged = []
    for name, value in CHANGED_SETTINGS.items():
        config = ExpertConfig(ik=quick, **{name: value})
        plan = Expert(piece, env.physics, config).plan
        planned_alike = all(
            np.array_equal(getattr(plan, part), getattr(default_plan, part))
            for part in ("state", "targets", "slack", "weights", "forearm_command")
        )
        if planned_alike and np.array_equal(commands_of(piece, env, config)[1], default_commands):
            unchanged.append(name)
    assert unchanged == []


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
        played = precision_recall_f1(searched.goal_keys[window], searched.key_activation[window])
        assert played[2] == chosen, (start, played, chosen)
    assert any(chosen > planned for _, planned, chosen in search.scores)
    assert searched.key_scores[2] > plain.key_scores[2]
    assert search.offsets[15:20].any() and not search.offsets[20:].any()


class CountedSearch(ForearmSearch):
    """The search, keeping the offsets and the F1 of every play on its copy."""

    def _score(self, snapshot, start, end, offsets):
        score = super()._score(snapshot, start, end, offsets)
        self.plays.append((start, offsets.copy(), score))
        return score


def test_a_robust_search_scores_each_candidate_by_its_moved_plays_too():
    piece = trajectory(12, [(A2, 9, 2, 5), (E3, 6, 5, 8), (A3, 5, 7, 10)])
    env = make_env(piece, seed=0)
    chosen = {}
    for rollouts, noise in ((0, 0.0), (2, 0.0), (2, 0.004)):
        config = SearchConfig(window=6, extra=0, samples=3, iterations=2,
                              robust_rollouts=rollouts, robust_noise=noise)  # fmt: skip
        search = CountedSearch(Expert(piece, env.physics), env.physics, config)
        search.plays = []
        play_episode(env, search, seed=0)
        chosen[rollouts, noise] = search.offsets.copy(), search.scores
        if rollouts:
            assert len(search.plays) % 3 == 0
            # each candidate's three plays: as given, then moved twice
            triples = [search.plays[i : i + 3] for i in range(0, len(search.plays), 3)]
            first_moves = {}  # window start -> the moves of its first candidate
            for (start, given, _), *moved in triples:
                moves = np.array([offsets - given for _, offsets, _ in moved])
                # every candidate of a window moved by the same draws, of the size asked for
                expected = first_moves.setdefault(start, moves)
                np.testing.assert_allclose(moves, expected, rtol=0, atol=1e-12)
                assert noise == 0 or 0 < np.std(moves) < 3 * noise
            for start, planned, best in search.scores:
                means = [np.mean([f1 for _, _, f1 in triple])
                         for triple in triples if triple[0][0] == start]  # fmt: skip
                assert planned == means[0] and best == max(means)
    # moves of zero play the candidate itself: the plain search's choice, the same candidates
    np.testing.assert_array_equal(chosen[2, 0.0][0], chosen[0, 0.0][0])
    assert chosen[2, 0.0][1] == chosen[0, 0.0][1]


def test_search_config_values_are_checked():
    for values in (
        {"window": 0}, {"samples": 0}, {"iterations": 0}, {"extra": -1}, {"min_spread": -0.1},
        {"elite_fraction": 0.0}, {"elite_fraction": 1.5}, {"robust_rollouts": -1},
        {"robust_noise": -0.001},
    ):  # fmt: skip
        with pytest.raises(ExpertError):
            SearchConfig(**values)
    assert SearchConfig.from_settings(["samples=24", "robust_noise=0.001"]) == SearchConfig(
        samples=24, robust_noise=0.001
    )
    for settings, reason in (
        (["sample=3"], "is not NAME=VALUE of window, extra"),
        (["window"], "is not NAME=VALUE"),
        (["window=two"], "'two' is not of type int"),
        (["window=0"], "window must be >= 1"),
    ):
        with pytest.raises(ExpertError, match=reason):
            SearchConfig.from_settings(settings)

"""PianoEnv: layout, timing, options, determinism and the vector env."""

import functools

import gymnasium
import numpy as np
import pytest

from piano_sim.actions import actuator_to_canonical, canonical_to_actuator
from piano_sim.env import PianoEnv, make_env
from piano_sim.errors import ConfigError
from piano_sim.goal import Goal, goal_window
from piano_sim.hands import joint_names
from piano_sim.physics import PianoPhysics, ctrl_range
from piano_sim.task import PianoTask

SORTED_LAYOUT = [  # RoboPianist's ConcatObservationWrapper order and sizes, L = 10
    ("fingering", 10),
    ("goal", 979),
    ("lh_shadow_hand/joints_pos", 26),
    ("piano/state", 88),
    ("piano/sustain_state", 1),
    ("rh_shadow_hand/joints_pos", 26),
]


@pytest.fixture
def melody(make_trajectory):
    # C4 for frames 0-9, E4 (key 43) for 11-19 with the right index finger, pedal on at 0-4.
    return make_trajectory(25, notes=[(39, 0, 10), (43, 11, 20)], sustain=range(5), fingers=[1, 1])


def test_observation_layout_for_l10(hand_dir, melody):
    env = make_env(melody, seed=0)
    observation, info = env.reset(seed=0)
    assert [(k, v.shape[0]) for k, v in observation.items()] == SORTED_LAYOUT
    assert list(env.observation_space.keys()) == [k for k, _ in SORTED_LAYOUT]
    assert env.observation_space.contains(observation)
    flat = env.flatten(observation)
    assert flat.shape == (1130,) and flat.dtype == np.float32
    goal = flat[10:989].reshape(11, 89)
    np.testing.assert_array_equal(goal[:, :88], melody.keys[:11])
    np.testing.assert_array_equal(goal[:, 88], melody.sustain[:11])
    np.testing.assert_array_equal(flat[:10], [0, 1, 0, 0, 0, 0, 0, 0, 0, 0])
    assert env.action_space.shape == (45,)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    assert info["key_activation"].shape == (88,) and info["key_activation"].dtype == bool
    assert set(info["reward_terms"]) == {"key_press", "sustain", "energy", "fingering", "forearm"}
    assert info["step"] == 0 and info["sustain_activation"] is False


@pytest.mark.parametrize(
    "options, size, action_size",
    [
        ({"action_reward_observation": True}, 1176, 45),
        ({"reduced_action_space": True}, 1124, 39),
        ({"reduced_action_space": True, "action_reward_observation": True}, 1164, 39),
        ({"n_steps_lookahead": 0}, 1130 - 890, 45),
    ],
)
def test_observation_size_follows_options(hand_dir, melody, options, size, action_size):
    env = make_env(melody, seed=0, **options)
    observation, _ = env.reset()
    assert env.flatten(observation).shape == (size,)
    assert env.action_space.shape == (action_size,)
    assert env.observation_space.contains(observation)


def test_step_scores_the_goal_seen_before_acting(hand_dir, melody):
    env = make_env(melody, seed=0)
    env.reset(seed=0)
    still = np.zeros(45)
    still[-1] = -1.0  # pedal up
    for step in range(12):
        observation, reward, terminated, truncated, info = env.step(still)
        np.testing.assert_array_equal(info["goal_keys"], melody.keys[step])
        assert info["goal_sustain"] == melody.sustain[step]
        np.testing.assert_array_equal(observation["goal"][:88], melody.keys[step + 1])
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        assert info["step"] == step + 1 and not (terminated or truncated)
    # Step 1 of a sounding, pedalled frame with nothing pressed: FACTS' worked example.
    env.reset(seed=0)
    _, _, _, _, info = env.step(still)
    assert info["reward_terms"]["key_press"] == pytest.approx(0.5001, abs=1e-4)
    assert info["reward_terms"]["sustain"] == pytest.approx(2.45e-4, rel=0.01)
    assert info["reward_terms"]["forearm"] == 0.5
    assert info["reward_terms"]["energy"] < 0


def test_step_command_applies_the_command_as_given(hand_dir, melody):
    env = make_env(melody, seed=0)
    low, high = env.physics.ctrl_range.T
    commands = np.random.default_rng(5).uniform(low, high, (6, len(low)))
    env.reset(seed=0)
    for step, command in enumerate(commands):
        _, reward, _, _, info = env.step_command(command)
        np.testing.assert_array_equal(env.physics.data.ctrl, command[:-1])
        np.testing.assert_array_equal(info["goal_keys"], melody.keys[step])
        assert info["step"] == step + 1 and np.isfinite(reward)
    # the canonical action of the same command lands on it only to its last bits
    env.reset(seed=0)
    env.step(actuator_to_canonical(commands[0], env.physics.ctrl_range))
    np.testing.assert_allclose(env.physics.data.ctrl, commands[0][:-1], rtol=0, atol=1e-12)
    with pytest.raises(ConfigError, match="shape"):
        env.step_command(commands[0][:-1])


def test_episode_lasts_the_trajectory_and_ends_in_truncation(hand_dir, make_trajectory):
    env = make_env(make_trajectory(7, notes=[(50, 0, 7)]), seed=0, initial_buffer_time=0.1)
    env.reset()
    assert env.num_steps == 9  # two frames of silence first
    endings = [env.step(np.zeros(45))[2:4] for _ in range(9)]
    assert endings == [(False, False)] * 8 + [(False, True)]


def test_wrong_press_termination(hand_dir, make_trajectory):
    silence = make_trajectory(30)
    for terminate in (False, True):
        env = make_env(silence, seed=0, wrong_press_termination=terminate)
        env.reset()
        env.physics.data.xfrc_applied[env.physics.model.body("piano/white_key_39").id, 2] = -10.0
        _, _, terminated, truncated, info = env.step(np.zeros(45))
        assert info["wrong_press"] and info["key_activation"][39]
        assert info["reward_terms"]["key_press"] == 0.0
        assert terminated == terminate and not truncated


def test_fingering_reward_human_and_optimal_transport(hand_dir, make_trajectory):
    silent_first = make_trajectory(10, notes=[(39, 2, 8)], fingers=[6])
    human = make_env(silent_first, seed=0)
    assert human.reset()[0]["fingering"].sum() == 0  # frame 0 is silent
    # RoboPianist: with annotations a silent frame scores 0.
    assert human.step(np.zeros(45))[4]["reward_terms"]["fingering"] == 0.0
    observation = human.step(np.zeros(45))[0]
    np.testing.assert_array_equal(observation["fingering"], np.eye(10)[6])  # left index
    # RoboPianist 1.0.10 without fingering: no fingering part (1120 values), four terms.
    ignored = make_env(silent_first, seed=0, ignore_fingering=True)
    observation, info = ignored.reset()
    assert "fingering" not in observation and ignored.flatten(observation).shape == (1120,)
    assert "fingering" not in ignored.observation_space
    assert tuple(info["reward_terms"]) == ("key_press", "sustain", "energy", "forearm")
    observation, reward, *_, info = ignored.step(np.zeros(45))
    assert tuple(info["reward_terms"]) == ("key_press", "sustain", "energy", "forearm")
    assert reward == sum(info["reward_terms"].values())
    # The optimal-transport term (RP1M) is an option: 1 on a silent frame, zero fingering part.
    ot = make_env(silent_first, seed=0, ignore_fingering=True, ot_fingering_reward=True)
    assert ot.flatten(ot.reset()[0]).shape == (1130,)
    assert ot.step(np.zeros(45))[4]["reward_terms"]["fingering"] == 1.0
    for _ in range(8):
        assert ot.step(np.zeros(45))[0]["fingering"].sum() == 0


def test_unfingered_trajectory_is_robopianist_by_default(hand_dir, make_trajectory):
    env = make_env(make_trajectory(10, notes=[(39, 2, 8)]), seed=0)
    observation, _ = env.reset()
    assert env.flatten(observation).shape == (1120,)
    assert "fingering" not in env.step(np.zeros(45))[4]["reward_terms"]


def test_last_observation_keeps_the_window_of_the_last_frame(hand_dir, make_trajectory):
    piece = make_trajectory(4, notes=[(39, 0, 2), (43, 3, 4)], sustain=[3], fingers=[1, 2])
    env = make_env(piece, seed=0, n_steps_lookahead=2)
    env.reset()
    for step in range(4):
        observation, _, _, truncated, _ = env.step(np.zeros(45))
        assert truncated == (step == 3)
    # RoboPianist leaves its goal (and fingering) at frame T-1 for the episode's last state.
    window = observation["goal"].reshape(3, 89)
    np.testing.assert_array_equal(window[0, :88], piece.keys[3])
    assert window[0, 88] == 1 and not window[1:].any()
    np.testing.assert_array_equal(observation["fingering"], np.eye(10)[2])


def test_sustain_command_is_not_clipped(hand_dir, melody):
    env = make_env(melody, seed=0)
    env.reset()
    command = canonical_to_actuator(np.zeros(45), env.physics.ctrl_range)
    command[-1] = 1.5
    observation = env.step_command(command)[0]
    assert env.physics.sustain_state == 1.5 and observation["piano/sustain_state"][0] == 1.5


def test_randomized_hand_positions(hand_dir, melody):
    env = make_env(melody, randomize_hand_positions=True)
    forearms = [env.physics.model.body(f"{p}_shadow_hand/{p}_forearm").id for p in ("rh", "lh")]
    offsets = []
    for seed in (1, 2, 1):
        env.reset(seed=seed)
        y = env.physics.data.xpos[forearms, 1] - [0.15, -0.15]
        assert y[0] == pytest.approx(y[1]) and abs(y[0]) <= 0.05
        offsets.append(y[0])
    assert offsets[0] == offsets[2] != offsets[1]


def test_accumulating_hand_offsets_as_robopianist(hand_dir, melody):
    fresh = make_env(melody, randomize_hand_positions=True)
    walk = make_env(melody, randomize_hand_positions=True, accumulate_hand_offsets=True)
    forearm = walk.physics.model.body("rh_shadow_hand/rh_forearm").id
    rest = walk.physics.model.body_pos[forearm, 1]
    expected = rest
    for seed in (1, 2, 3):
        fresh.reset(seed=seed)
        walk.reset(seed=seed)
        # each reset adds its own draw (the fresh env's offset) to the place of the last one
        expected += fresh.physics.hand_offset
        assert walk.physics.model.body_pos[forearm, 1] == expected
    assert walk.physics.hand_offset == pytest.approx(expected - rest, abs=1e-15)
    snapshot = walk.physics.snapshot()
    other = make_env(melody).physics
    other.restore(snapshot)
    assert other.model.body_pos[forearm, 1] == expected


def test_one_conversion_for_float32_and_float64_actions():
    ranges = ctrl_range()
    action = np.random.default_rng(3).uniform(-1.2, 1.2, (20, 45)).astype(np.float32)
    wide = canonical_to_actuator(action.astype(np.float64), ranges)
    np.testing.assert_array_equal(canonical_to_actuator(action, ranges), wide)
    low, high = ranges.T
    np.testing.assert_array_equal(
        wide, 0.5 * (np.clip(action.astype(np.float64), -1, 1) + 1.0) * (high - low) + low
    )


def test_same_seed_and_actions_give_identical_episodes(hand_dir, melody):
    def rollout():
        env = make_env(melody, seed=0, randomize_hand_positions=True)
        actions = np.random.default_rng(7).uniform(-1, 1, (15, 45))
        observations, rewards = [env.flatten(env.reset()[0])], []
        for action in actions:
            observation, reward, *_ = env.step(action)
            observations.append(env.flatten(observation))
            rewards.append(reward)
        return np.array(observations), np.array(rewards)

    (obs_a, rew_a), (obs_b, rew_b) = rollout(), rollout()
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    assert np.ptp(obs_a[:, -26:], axis=0).max() > 0.01  # the hands did move


def test_async_vector_env_with_two_workers(hand_dir, melody):
    envs = gymnasium.vector.AsyncVectorEnv(
        [functools.partial(make_env, melody, seed=i) for i in range(2)]
    )
    try:
        observations, infos = envs.reset(seed=0)
        assert observations["goal"].shape == (2, 979)
        actions = np.random.default_rng(0).uniform(-1, 1, (3, 2, 45))
        for action in actions:
            observations, rewards, terminated, truncated, infos = envs.step(action)
        assert rewards.shape == (2,) and np.isfinite(rewards).all()
        assert infos["key_activation"].shape == (2, 88)
        assert infos["reward_terms"]["key_press"].shape == (2,)
        assert (infos["step"] == 3).all()
    finally:
        envs.close()


def test_task_steps_with_an_external_goal(hand_dir, neutral_command):
    task = PianoTask(PianoPhysics(hand_dir=hand_dir))
    task.reset()
    keys = np.zeros((11, 88))
    keys[0, 39] = 1.0
    window = goal_window(keys, np.zeros(11))
    assert window.shape == (11, 89) and window[0, 39] == 1.0 and not window[:, 88].any()
    goal = Goal(window=window, fingering=np.zeros(10))
    observation = task.observation(goal)
    np.testing.assert_array_equal(observation["goal"], window.reshape(-1))
    result = task.step(neutral_command(task.physics), goal)
    assert result.reward_terms["key_press"] == pytest.approx(0.5001, abs=1e-4)
    assert not result.song_over and task.num_steps is None
    with pytest.raises(ConfigError, match="no trajectory"):
        task.step(neutral_command(task.physics))
    with pytest.raises(ConfigError, match="command must have shape"):
        task.step(np.zeros(3), goal)
    with pytest.raises(ConfigError, match="goal window"):
        Goal(window=np.zeros((11, 88)), fingering=np.zeros(10))


def test_bad_input_gets_a_clear_error(hand_dir, melody, make_trajectory):
    with pytest.raises(ConfigError, match="unknown option.*lookahead"):
        make_env(melody, lookahead=3)
    with pytest.raises(ConfigError, match="control_timestep"):
        make_env(make_trajectory(5, control_timestep=0.02))
    with pytest.raises(ConfigError, match="piece name or a NoteTrajectory"):
        make_env(42)
    with pytest.raises(ConfigError, match="multiple of"):
        make_env(make_trajectory(5, control_timestep=0.0123), control_timestep=0.0123)
    env = PianoEnv(melody)
    with pytest.raises(ConfigError, match="reset"):
        env.step(np.zeros(45))
    env.reset()
    with pytest.raises(ConfigError, match="action must have shape"):
        env.step(np.zeros(44))


def test_make_env_loads_a_named_piece(hand_dir):
    pytest.importorskip("piano_score.music")
    env = make_env("twinkle", seed=0)
    observation, info = env.reset(seed=0)
    assert env.flatten(observation).shape == (1130,)
    assert env.num_steps > 0 and info["key_activation"].shape == (88,)


def test_names_and_ranges_without_an_env(physics):
    """What the policy node needs to map topics and commands, with or without a PianoPhysics."""
    assert joint_names() == physics.joint_names
    assert len(joint_names(reduced_action_space=True)) == 46
    ranges = ctrl_range()
    np.testing.assert_array_equal(ranges, physics.ctrl_range)
    canonical = np.linspace(-1, 1, 45)
    command = canonical_to_actuator(canonical, ranges)
    np.testing.assert_allclose(command[[0, -1]], [ranges[0, 0], 1.0])
    np.testing.assert_allclose(actuator_to_canonical(command, ranges), canonical, atol=1e-12)
    np.testing.assert_allclose(canonical_to_actuator(np.full(45, 3.0), ranges), ranges[:, 1])

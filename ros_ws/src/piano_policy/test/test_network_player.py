"""A network plays an in-process episode through the same runner as the scripted expert."""

import numpy as np
import pytest
import torch

from piano_eval.episodes import play_episode
from piano_policy.envs import EnvSpecError
from piano_policy.layout import ObservationLayout
from piano_policy.network_player import NetworkPlayer
from piano_policy.policy import Policy
from piano_score.trajectory import NUM_KEYS, NoteTrajectory
from piano_sim.env import make_env

torch.set_num_threads(1)


@pytest.fixture
def env():
    keys = np.zeros((6, NUM_KEYS), bool)
    keys[2:5, 40] = True
    fingers = np.where(keys, 1, -1).astype(np.int8)
    piece = NoteTrajectory(keys=keys, sustain=np.zeros(6, bool), key_fingers=fingers, name="few")
    return make_env(piece, seed=0)


def network(env, small_network, seed):
    layout = ObservationLayout.from_space(env.observation_space)
    return Policy.fresh(layout, small_network("mlp"), seed=seed)


def test_a_fresh_network_plays_as_it_does_stepping_the_env_itself(env, small_network):
    policy = network(env, small_network, seed=3)
    episode = play_episode(env, NetworkPlayer(policy, env), seed=0)
    played_joints = env.physics.joint_positions.copy()
    assert len(episode) == env.num_steps and episode.key_activation.shape == (env.num_steps, 88)
    observation, _ = env.reset(seed=0)
    keys = []
    for _ in range(env.num_steps):
        observation, _, _, _, info = env.step(policy.act(env.flatten(observation)))
        keys.append(info["key_activation"])
    assert np.array_equal(episode.key_activation, keys)
    assert np.array_equal(played_joints, env.physics.joint_positions)
    other = play_episode(env, NetworkPlayer(network(env, small_network, seed=4), env), seed=0)
    assert len(other) == len(episode)
    assert not np.array_equal(env.physics.joint_positions, played_joints)


def test_a_checkpoint_plays_in_process(env, small_network, tmp_path):
    policy = network(env, small_network, seed=3)
    policy.save(tmp_path / "policy.pt")
    play_episode(env, NetworkPlayer(policy, env), seed=0)
    fresh_joints = env.physics.joint_positions.copy()
    loaded = NetworkPlayer.from_checkpoint(tmp_path / "policy.pt", env)
    episode = play_episode(env, loaded, seed=0)
    assert np.array_equal(env.physics.joint_positions, fresh_joints)
    assert set(episode.scores()) >= {"key_f1", "sustain_f1"}


def test_the_player_keeps_to_the_env_s_step(env, small_network):
    player = NetworkPlayer(network(env, small_network, seed=3), env)
    env.reset(seed=0)
    command = player.act(0, env.physics.joint_positions)
    assert command.shape == (len(env.physics.ctrl_range),)
    low, high = env.physics.ctrl_range.T
    assert np.all(command >= low) and np.all(command <= high)
    with pytest.raises(EnvSpecError, match="asked for step 3, but the env is at step 0"):
        player.act(3, env.physics.joint_positions)

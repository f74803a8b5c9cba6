"""Residual players: a network that corrects the expert, in-process and in its checkpoint."""

import json

import numpy as np
import pytest
import torch

from piano_eval.episodes import play_episode
from piano_eval.metrics import precision_recall_f1
from piano_expert.expert import Expert
from piano_policy.checkpoint import CheckpointError
from piano_policy.config import ConfigError
from piano_policy.envs import PIANO, make_env
from piano_policy.network_player import NetworkPlayer
from piano_policy.networks import NetworkConfig
from piano_policy.policy import Policy
from piano_policy.residual import (
    INITIAL_STD,
    ExpertBase,
    Residual,
    corrected_command,
    zero_correction,
)
from piano_policy.train import TrainConfig, train

torch.set_num_threads(1)


def residual_policy(env, scale=0.1, offsets=None, seed=0):
    policy = Policy.fresh(env.layout, NetworkConfig(encoder="rnn", hidden_dims=(32,)), seed)
    zero_correction(policy.actor)
    policy.residual = Residual(scale, offsets)
    return policy


def keys_played_in(env, policy) -> np.ndarray:
    """The keys down after each step of one deterministic episode of ``policy`` in ``env``."""
    observation, _ = env.reset(seed=0)
    activations, done = [], False
    while not done:
        observation, _, terminated, truncated, info = env.step(policy.act(observation))
        activations.append(info["key_activation"])
        done = terminated or truncated
    return np.array(activations)


def test_a_fresh_residual_plays_the_expert_s_episode_bit_for_bit(twinkle_opening):
    piece = str(twinkle_opening[0])
    env = make_env(PIANO, piece, {}, 0, residual=Residual(0.1))
    policy = residual_policy(env)
    activations = keys_played_in(env, policy)
    residual_joints = env.unwrapped.physics.joint_positions.copy()

    piano = make_env(PIANO, piece, {}, 0).unwrapped
    expert = Expert(piano.task.trajectory, piano.physics)
    episode = play_episode(piano, expert, seed=0)
    assert np.array_equal(activations, episode.key_activation)
    assert episode.key_activation.any()  # the expert pressed keys: the comparison means something
    assert np.array_equal(residual_joints, piano.physics.joint_positions)

    # the episode runner's player of a network plays a residual as the env does
    player = make_env(PIANO, piece, {}, 0).unwrapped
    played = play_episode(player, NetworkPlayer(policy, player), seed=0)
    assert np.array_equal(played.key_activation, episode.key_activation)


def test_a_correcting_residual_plays_in_the_episode_runner_as_in_its_env(twinkle_opening):
    piece = str(twinkle_opening[0])
    env = make_env(PIANO, piece, {}, 0, residual=Residual(0.1))
    policy = residual_policy(env)
    with torch.no_grad():  # a correction that depends on the observation
        policy.actor.mean.weight.normal_(0.0, 0.05, generator=torch.Generator().manual_seed(0))
    activations = keys_played_in(env, policy)

    piano = make_env(PIANO, piece, {}, 0).unwrapped
    played = play_episode(piano, NetworkPlayer(policy, piano), seed=0)
    assert np.array_equal(played.key_activation, activations)
    expert = Expert(piano.task.trajectory, piano.physics)
    other = make_env(PIANO, piece, {}, 0).unwrapped
    play_episode(other, expert, seed=0)
    # the correction moved the hands: the comparison is of something other than the expert
    assert not np.allclose(other.physics.joint_positions, piano.physics.joint_positions)


def test_a_fresh_residual_explores_gently_around_the_expert(twinkle_opening):
    env = make_env(PIANO, str(twinkle_opening[0]), {}, 0)
    policy = residual_policy(env)
    observations = torch.zeros(4, env.layout.size)
    mean, log_std = policy.actor(observations)
    assert torch.equal(mean, torch.zeros_like(mean))
    assert torch.allclose(log_std, torch.full_like(log_std, np.log(INITIAL_STD)))


def test_a_correction_moves_the_command_by_its_scale_of_the_half_range_and_stays_in_range():
    ranges = np.array([[-1.0, 1.0], [0.0, 2.0], [0.0, 0.5]])
    expert = np.array([0.2, 1.9, 0.6])  # the last beyond its range, as the IK may ask
    assert np.array_equal(corrected_command(expert, np.zeros(3), 0.1, ranges)[:2], expert[:2])
    moved = corrected_command(expert, np.array([1.0, 1.0, -1.0]), 0.1, ranges)
    assert moved == pytest.approx([0.3, 2.0, 0.5])  # +0.1; clipped at 2; 0.575 clipped at 0.5
    # a correction beyond [-1, 1] counts as its bound
    assert np.array_equal(
        corrected_command(expert, np.array([5.0, 0, 0]), 0.1, ranges),
        corrected_command(expert, np.array([1.0, 0, 0]), 0.1, ranges),
    )


def test_a_residual_checkpoint_keeps_what_it_corrects_and_damage_is_refused(
    twinkle_opening, tmp_path
):
    env = make_env(PIANO, str(twinkle_opening[0]), {}, 0)
    offsets = np.linspace(0, 0.01, 2 * (env.unwrapped.num_steps + 1)).reshape(-1, 2)
    policy = residual_policy(env, 0.25, offsets)
    policy.save(tmp_path / "residual.pt")
    loaded = Policy.from_checkpoint(tmp_path / "residual.pt")
    assert loaded.residual.scale == 0.25
    assert np.array_equal(loaded.residual.forearm_offsets, offsets)
    plain = Policy.fresh(env.layout, NetworkConfig(encoder="mlp", hidden_dims=(8,)), 0)
    plain.save(tmp_path / "plain.pt")
    assert Policy.from_checkpoint(tmp_path / "plain.pt").residual is None

    payload = torch.load(tmp_path / "residual.pt", weights_only=True)
    payload["residual"] = {"scale": -1.0}
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="no valid residual description"):
        Policy.from_checkpoint(tmp_path / "bad.pt")
    trajectory = env.unwrapped.task.trajectory
    with pytest.raises(ConfigError, match="its own piece"):
        ExpertBase(trajectory, env.unwrapped.physics, offsets[:-3])
    with pytest.raises(ConfigError, match="its own piece"):  # the runner's player refuses it too
        NetworkPlayer(residual_policy(env, 0.25, offsets[:-3]), env.unwrapped)


def test_train_learns_a_residual_that_starts_at_the_expert_s_f1(twinkle_opening, tmp_path):
    steps = twinkle_opening[1]
    config = TrainConfig(
        out=str(tmp_path / "run"),
        piece=str(twinkle_opening[0]),
        residual_scale=0.1,
        steps=2 * steps,
        eval_interval=steps,
        warmup=steps + 1,  # the first evaluation comes before the first update
        random_steps=0,
        checkpoint_interval=steps,
        threads=1,
        network=NetworkConfig(encoder="rnn", hidden_dims=(32,), recurrent_size=16),
    )
    train(config)
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    first = dict(zip(rows[0].split(","), rows[1].split(",")))
    # before any update it plays the expert's episode: the expert's key F1 (train's eval seed
    # is another, but the piano env's episodes do not depend on it without a hand offset)
    piano = make_env(PIANO, config.piece, {}, 0).unwrapped
    trajectory = piano.task.trajectory
    episode = play_episode(piano, Expert(trajectory, piano.physics), seed=0)
    expected = precision_recall_f1(trajectory.keys, episode.key_activation)[2]
    assert float(first["key_f1"]) == pytest.approx(expected, abs=1e-12)
    last = Policy.from_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert last.residual is not None and last.residual.scale == 0.1
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["residual_scale"] == 0.1
    with pytest.raises(ConfigError, match="residual"):
        TrainConfig(env="gymnasium:Pendulum-v1", residual_scale=0.1)

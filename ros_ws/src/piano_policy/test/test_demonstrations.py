"""Learning from the expert's demonstrations: a real performance recorded by ./scripts/play."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.tensorboard import SummaryWriter

from piano_eval.bag import BagError
from piano_policy.droq import DroQ, DroQConfig
from piano_policy.layout import ObservationLayout
from piano_policy.networks import NetworkConfig
from piano_policy.replay import concatenate
from piano_policy.train import TrainConfig, Trainer, main
from piano_policy.transitions import load_demonstrations
from piano_score.music import export, load_score
from piano_sim.observation import observation_space
from piano_sim.physics import PianoPhysics

ROOT = Path(__file__).resolve().parents[4]
SMALL = dict(hidden_dims=(32, 32), recurrent_size=32)
SMALL_FLAGS = ["--hidden-dims", "32", "32", "--recurrent-size", "32", "--batch-size", "32",
               "--threads", "1", "--device", "cpu"]  # fmt: skip


@pytest.fixture(scope="module")
def demonstration(tmp_path_factory):
    """(piece, bag, steps): the expert playing twinkle's first 2 s through the graph."""
    folder = tmp_path_factory.mktemp("demonstration")
    score = load_score("twinkle")
    piece = folder / "opening.mid"
    opening = [n for n in score.notes if n.offset <= 2.0]
    export(type(score)(notes=opening, sustain=[], name="twinkle_opening"), piece)
    env = dict(os.environ, ROS_LOG_DIR=str(folder / "ros_log"))
    # A domain of its own (1..100), away from the graph fixture's first ones for this pid.
    env["ROS_DOMAIN_ID"] = str(1 + (os.getpid() * 7 + 50) % 100)
    # One retry: on a loaded machine the graph can miss its start (a play issue, not learning's).
    for attempt in range(2):
        out = folder / f"run{attempt}"
        cmd = ["ros2", "run", "piano_expert", "demonstrate", "--piece", piece, "--out", out,
               "--timeout", "60"]  # fmt: skip
        result = subprocess.run(
            [str(c) for c in cmd], env=env, cwd=ROOT, capture_output=True, text=True, timeout=300
        )
        if result.returncode == 0:
            break
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    return piece, out / "bag", len(load_score(str(piece)).trajectory())


@pytest.fixture(scope="module")
def physics():
    return PianoPhysics()


def demo_replay(bag, physics):
    layout = ObservationLayout.from_space(observation_space(10, physics.joints_per_hand))
    return load_demonstrations([bag], layout, physics.joint_names, physics.ctrl_range, 1000)


def test_a_demonstration_bag_gives_every_step_of_the_performance(demonstration, physics):
    _, bag, steps = demonstration
    replay, loaded = demo_replay(bag, physics)
    assert loaded == [(str(bag), steps, None)] and len(replay) == steps
    transitions = replay.transitions()
    assert np.abs(transitions.action).max() <= 1.0 and transitions.action.std(axis=0).max() > 0
    # consecutive rows chain: the next observation of step t is the observation of step t + 1
    assert np.array_equal(transitions.next_obs[:-1], transitions.obs[1:])
    # the episode's end as recorded (mcap's reader, rclpy's decoder): a termination stops the
    # bootstrap (discount 0), the end of the piece is a truncation that bootstraps (discount 1)
    end = recorded_end(bag)
    assert end.step == steps
    assert transitions.discount[-1] == (0.0 if end.terminated else 1.0)
    assert (transitions.discount[:-1] == 1.0).all()


def recorded_end(bag):
    """The END EpisodeEvent of a bag's one episode."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    from piano_interfaces.msg import EpisodeEvent

    [mcap_file] = Path(bag).glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        events = [
            deserialize_message(message.data, EpisodeEvent)
            for _, channel, message in make_reader(stream).iter_messages()
            if channel.topic == "/piano/episode"
        ]
    [end] = [event for event in events if event.event == EpisodeEvent.END]
    return end


def test_a_bag_without_the_streams_is_named(tmp_path, physics):
    with pytest.raises(BagError, match="no_bag"):
        demo_replay(tmp_path / "no_bag", physics)


def test_behaviour_cloning_lowers_the_imitation_loss_on_held_out_steps(demonstration, physics):
    _, bag, _ = demonstration
    replay, _ = demo_replay(bag, physics)
    everything = replay.transitions()
    steps = np.arange(len(everything.action))
    held_out = steps % 5 == 4
    agent = DroQ(replay.layout, replay.action_dim, NetworkConfig(encoder="mlp", **SMALL),
                 DroQConfig(actor_lr=1e-3), seed=0)  # fmt: skip

    def batch(rows):
        return agent.batch({k: v[rows] for k, v in vars(everything).items()})

    test_batch = batch(held_out)
    rng = np.random.default_rng(0)
    with torch.no_grad():
        before = float(agent.bc_loss(test_batch))
    for _ in range(150):
        agent.bc_update(batch(rng.choice(steps[~held_out], 32)))
    with torch.no_grad():
        after = float(agent.bc_loss(test_batch))
    assert after < 0.5 * before, (before, after)


def test_a_mixed_batch_holds_the_requested_share_of_demonstrations(demonstration, tmp_path):
    piece, bag, _ = demonstration
    config = TrainConfig(
        piece=str(piece), demonstrations=(str(bag),), bc_updates=0, demo_ratio=0.25,
        steps=20, warmup=100, eval_interval=1000, out=str(tmp_path / "run"), device="cpu",
        network=NetworkConfig(encoder="mlp", **SMALL), droq=DroQConfig(batch_size=64),
    )  # fmt: skip
    trainer = Trainer(config)
    try:
        trainer.start()
        with SummaryWriter(str(tmp_path / "tensorboard")) as writer:
            trainer.run(writer)
        demo_actions = {a.tobytes() for a in trainer.demonstrations.transitions().action}
        own_actions = {a.tobytes() for a in trainer.replay.transitions().action}
        batch, demonstrated = trainer.sample()
    finally:
        trainer.close()
    assert not demo_actions & own_actions  # uniform random warm-up actions, not the expert's
    from_demos = np.array([a.tobytes() in demo_actions for a in batch.action])
    assert len(from_demos) == 64 and from_demos.sum() == demonstrated == 16
    assert from_demos[:demonstrated].all()  # the rows bc_weight clones
    assert all(a.tobytes() in own_actions for a in batch.action[~from_demos])


def test_concatenate_keeps_the_order_of_its_parts(demonstration, physics):
    _, bag, _ = demonstration
    replay, _ = demo_replay(bag, physics)
    a, b = replay.sample(3, np.random.default_rng(1)), replay.sample(2, np.random.default_rng(2))
    joined = concatenate([a, b])
    assert np.array_equal(joined.obs, np.concatenate([a.obs, b.obs]))
    assert np.array_equal(joined.reward, np.concatenate([a.reward, b.reward]))


def test_training_with_demonstrations_runs_end_to_end(demonstration, tmp_path, subprocess_env):
    piece, bag, _ = demonstration
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "piano_policy.train", "--piece", str(piece), "--demonstrations",
         str(bag), "--bc-updates", "50", "--steps", "300", "--warmup", "100",
         "--eval-interval", "150", "--encoder", "mlp", "--out", str(out), *SMALL_FLAGS],
        env=subprocess_env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    with open(out / "metrics.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [int(r["step"]) for r in rows] == [150, 300]
    assert (out / "checkpoints" / "last.pt").exists()


def test_a_bad_demonstration_is_a_one_line_error(tmp_path, capsys):
    missing = tmp_path / "none"
    status = main(["--demonstrations", str(missing), "--out", str(tmp_path / "run"),
                   "--encoder", "mlp", "--replay-capacity", "100", *SMALL_FLAGS])  # fmt: skip
    error = capsys.readouterr().err
    assert status == 2 and error.startswith("train: error: ") and str(missing) in error
    assert error.count("\n") == 1

"""The Learner's sources: several bags and live graphs together, each a replay stream of its
own, with their counters; resuming on another kind of device. Bags are real performances."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from piano_eval.bag import DecodedMessages
from piano_policy.droq import DroQConfig
from piano_policy.layout import ObservationLayout
from piano_policy.learner import (
    Learner,
    LearnerConfig,
    LearnerWorker,
    RateLimiter,
    portable_generator_state,
)
from piano_policy.networks import NetworkConfig
from piano_policy.train import TrainConfig, Trainer
from piano_policy.transitions import stream_topics
from piano_score.music import export, load_score
from piano_sim.observation import observation_space
from piano_sim.physics import PianoPhysics

ROOT = Path(__file__).resolve().parents[4]
SMALL = NetworkConfig(encoder="mlp", hidden_dims=(32, 32))


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """(piece, [bag, bag], steps): one performance of twinkle's first 1.5 s by the expert
    through the graph, and a copy of it: two bags that both number their episode 0."""
    folder = tmp_path_factory.mktemp("recordings")
    score = load_score("twinkle")
    piece = folder / "opening.mid"
    export(type(score)(notes=[n for n in score.notes if n.offset <= 1.5], sustain=[],
                       name="twinkle_opening"), piece)  # fmt: skip
    env = dict(os.environ, ROS_LOG_DIR=str(folder / "ros_log"))
    env["ROS_DOMAIN_ID"] = str(1 + (os.getpid() * 7 + 60) % 100)
    for attempt in range(2):  # a loaded machine can miss a graph's start
        out = folder / f"run{attempt}"
        cmd = ["ros2", "run", "piano_expert", "demonstrate", "--piece", str(piece), "--out",
               str(out), "--timeout", "60"]  # fmt: skip
        result = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True,
                                timeout=300)  # fmt: skip
        if result.returncode == 0:
            break
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    second = folder / "second_bag"
    shutil.copytree(out / "bag", second)
    return piece, [out / "bag", second], len(load_score(str(piece)).trajectory())


@pytest.fixture(scope="module")
def physics():
    return PianoPhysics()


def make_learner(tmp_path, physics, num_streams, **changes):
    layout = ObservationLayout.from_space(observation_space(10, physics.joints_per_hand))
    config = LearnerConfig(**{"out": str(tmp_path), "device": "cpu", "replay_capacity": 2000,
                              **changes})  # fmt: skip
    return Learner(config, layout, 45, SMALL, DroQConfig(batch_size=16), num_streams)


def test_two_bags_numbering_the_same_episode_are_both_learned_from(recordings, physics, tmp_path):
    _, bags, steps = recordings
    learner = make_learner(tmp_path, physics, 2, warmup=2 * steps)
    sources = [learner.add_source(str(bag), "bag", physics.joint_names, physics.ctrl_range)
               for bag in bags]  # fmt: skip
    loaded = [learner.load_bag(source) for source in sources]
    assert loaded == [(steps, None), (steps, None)]
    assert len(learner.replay) == 2 * steps and learner.ready()
    for source in sources:
        assembler = source.assembler
        assert (assembler.published, assembler.received, assembler.transitions) == (steps,) * 3
        assert assembler.dropped == 0 and assembler.episodes == 1
    assert learner.describe_sources() == f"{2 * steps} from 2 bag(s)"
    assert sources[0].counts() == (
        f"{bags[0]}: published {steps}, received {steps}, stored {steps}, dropped 0"
    )
    # the two streams hold the same performance: every transition twice
    transitions = learner.replay.transitions()
    assert np.array_equal(transitions.action[:steps], transitions.action[steps:])
    assert learner.learn(3) is False and learner.updates == 3


def test_a_live_graph_beside_a_bag_keeps_its_episodes(recordings, physics, tmp_path):
    """The live graph's episode 0 is not the bag's episode 0: none of it is dropped."""
    _, bags, steps = recordings
    learner = make_learner(tmp_path, physics, 2, warmup=10 * steps)
    bag = learner.add_source(str(bags[0]), "bag", physics.joint_names, physics.ctrl_range)
    learner.load_bag(bag)
    live = learner.add_source("/piano", "graph", physics.joint_names, physics.ctrl_range)
    topics = stream_topics()
    messages = DecodedMessages(bags[1], {topic: kind for topic, (kind, _) in topics.items()})
    for topic, msg in messages:  # as the subscriptions get them, with no flush at the end
        getattr(live.assembler, topics[topic][1])(msg)
    assert live.assembler.transitions == steps and live.assembler.dropped == 0
    assert len(learner.replay) == 2 * steps
    assert learner.describe_sources() == f"{2 * steps} from 1 bag(s) and 1 graph(s)"
    assert not learner.ready()  # warmup is 10 episodes


def test_train_learns_from_two_demonstration_bags(recordings, tmp_path):
    piece, bags, steps = recordings
    config = TrainConfig(
        piece=str(piece), demonstrations=tuple(map(str, bags)), bc_updates=2, steps=2,
        warmup=100, eval_interval=1000, out=str(tmp_path / "run"), device="cpu",
        network=SMALL, droq=DroQConfig(batch_size=16),
    )  # fmt: skip
    trainer = Trainer(config)
    try:
        trainer.start()
        assert len(trainer.demonstrations) == 2 * steps
        assert trainer.demonstrations.num_streams == 2 and trainer.learner.bc_updates == 2
    finally:
        trainer.close()


def test_the_rate_limiter_holds_when_behind_and_releases_once_caught_up():
    limiter = RateLimiter(samples_per_insert=2, warmup=10, tolerance=4)
    assert limiter.observe(updates=0, stored=10) is None  # the warm-up owes nothing
    assert limiter.observe(updates=0, stored=12) is None  # 4 owed: within the tolerance
    assert limiter.observe(updates=0, stored=13) is True and limiter.holding
    assert limiter.observe(updates=5, stored=13) is None  # still 1 owed
    assert limiter.observe(updates=6, stored=13) is False and not limiter.holding
    assert not limiter.ahead(updates=6, stored=13)
    assert limiter.ahead(updates=10, stored=13)  # an 11th update would be 5 ahead


def test_the_limiter_counts_every_transition_stored_not_what_a_full_replay_keeps(
    recordings, physics, tmp_path
):
    _, bags, steps = recordings
    learner = make_learner(tmp_path, physics, 2, warmup=0, replay_capacity=steps)
    for bag in bags:  # each stream keeps the latest half of its bag
        learner.load_bag(learner.add_source(str(bag), "bag", physics.joint_names,
                                            physics.ctrl_range))  # fmt: skip
    assert learner.stored == 2 * steps > len(learner.replay)
    holds = []
    limiter = RateLimiter(samples_per_insert=1, warmup=0, tolerance=4)
    worker = LearnerWorker(learner, log=print, live=True, limiter=limiter, on_hold=holds.append)
    learner.agent.updates = len(learner.replay)  # caught up with the replay, not the inserts
    worker.observe()
    assert holds == [True]
    learner.agent.updates = 2 * steps
    worker.observe()
    assert holds == [True, False]


def test_a_generator_state_of_another_device_is_mapped_not_refused():
    cpu = torch.Generator().manual_seed(3)
    # a CUDA generator's state is its Philox seed and offset: 16 bytes
    cuda_state = torch.tensor(list(range(16)), dtype=torch.uint8)
    with pytest.warns(UserWarning, match="saved on another kind of device"):
        state = portable_generator_state(cpu, cuda_state, "explore")
    cpu.set_state(state)
    first = torch.rand(4, generator=cpu)
    with pytest.warns(UserWarning):
        cpu.set_state(portable_generator_state(cpu, cuda_state, "explore"))
    assert torch.equal(torch.rand(4, generator=cpu), first)  # same saved state, same draws
    own = torch.Generator().manual_seed(5).get_state()
    assert torch.equal(portable_generator_state(cpu, own, "explore"), own)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_a_cpu_state_continues_on_cuda():
    cuda = torch.Generator("cuda")
    with pytest.warns(UserWarning):
        cuda.set_state(portable_generator_state(cuda, torch.Generator().get_state(), "update"))
    assert torch.rand(2, generator=cuda, device="cuda").shape == (2,)

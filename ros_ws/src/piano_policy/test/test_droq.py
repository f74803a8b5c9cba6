import importlib.util
import io
import math
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
import torch

from piano_policy.config import ConfigError
from piano_policy.droq import Batch, DroQ, DroQConfig
from piano_policy.replay import ReplayBuffer


def filled_replay(layout, observations, steps=60, seed=0):
    rng = np.random.default_rng(seed)
    replay = ReplayBuffer(layout, 45, capacity=200)
    obs = observations(layout, steps + 1, seed)
    for t in range(steps):
        replay.add(0, obs[t], rng.uniform(-1, 1, 45), rng.random(), 1.0)
    replay.close(0, obs[steps])
    return replay


def agent_of(layout, network, seed=0, **changes):
    return DroQ(layout, 45, network, DroQConfig(batch_size=32, **changes), seed)


def test_defaults_are_the_seed_and_robopianist_hyperparameters():
    config = DroQConfig()
    assert (config.gamma, config.tau, config.batch_size, config.num_critics) == (
        0.84,
        0.005,
        256,
        2,
    )
    assert config.actor_lr == config.critic_lr == config.temperature_lr == 3e-4
    assert (config.initial_temperature, config.utd_ratio) == (1.0, 1)
    with pytest.raises(ConfigError, match="gamma"):
        DroQConfig(gamma=1.5)


def test_agent_has_two_critics_initial_temperature_one_and_target_entropy(layout, small_network):
    agent = agent_of(layout, small_network("rnn"))
    assert agent.critics.num_critics == agent.target_critics.num_critics == 2
    assert agent.log_alpha.exp().item() == pytest.approx(1.0)
    assert agent.target_entropy == -22.5
    for online, target in zip(
        agent.critics.state_dict().values(), agent.target_critics.state_dict().values()
    ):
        assert torch.equal(online, target)


def test_one_critic_step_on_a_fixed_batch_reduces_the_critic_loss(
    layout, small_network, observations
):
    agent = agent_of(layout, small_network("rnn", critic_dropout=0.0))
    batch = agent.batch(
        vars(filled_replay(layout, observations).sample(32, np.random.default_rng(1)))
    )
    state = agent.generator.get_state()

    def loss():  # the same next actions every time: a generator in the same state
        with torch.no_grad():
            return agent.critic_loss(batch, torch.Generator().set_state(state))[0].item()

    before = loss()
    agent.update_critics(batch)
    assert loss() < before


def test_the_update_moves_targets_by_tau_and_temperature_against_the_entropy_gap(
    layout, small_network, observations
):
    agent = agent_of(layout, small_network("mlp"))
    batch = agent.batch(
        vars(filled_replay(layout, observations).sample(32, np.random.default_rng(1)))
    )
    old_targets = [p.clone() for p in agent.target_critics.parameters()]
    info = agent.update([batch])
    for old, target, online in zip(
        old_targets, agent.target_critics.parameters(), agent.critics.parameters()
    ):
        assert torch.allclose(target, old + 0.005 * (online - old), atol=1e-7)
    # α starts at 1; one Adam step moves log α by about lr against sign(entropy - target)
    expected = math.exp(-3e-4 * math.copysign(1.0, info["entropy"].item() + 22.5))
    assert info["temperature"].item() == pytest.approx(expected, rel=1e-4)
    assert set(info) >= {"critic_loss", "actor_loss", "temperature", "entropy", "q"}


def test_same_seed_on_cpu_gives_identical_first_ten_updates_and_another_seed_does_not(
    layout, small_network, observations
):
    replay = filled_replay(layout, observations)

    def run(seed):
        agent, rng = agent_of(layout, small_network("rnn"), seed), np.random.default_rng(3)
        torch.manual_seed(seed)  # the global RNG must not matter
        losses = [
            agent.update([agent.batch(vars(replay.sample(32, rng)))])["critic_loss"].item()
            for _ in range(10)
        ]
        return losses, [p.detach().clone() for p in agent.actor.parameters()]

    first, second, other = run(0), run(0), run(1)
    assert first[0] == second[0]
    assert all(torch.equal(a, b) for a, b in zip(first[1], second[1]))
    assert first[0] != other[0]


def test_state_dict_round_trip_continues_identically(layout, small_network, observations):
    replay = filled_replay(layout, observations)
    agent = agent_of(layout, small_network("gru"))
    agent.update([agent.batch(vars(replay.sample(32, np.random.default_rng(0))))])
    saved = io.BytesIO()
    torch.save({"actor": agent.actor.state_dict(), "agent": agent.state_dict()}, saved)
    saved.seek(0)
    state = torch.load(saved, weights_only=True)
    copy = agent_of(layout, small_network("gru"), seed=9)
    copy.actor.load_state_dict(state["actor"])
    copy.load_state_dict(state["agent"])
    batch = agent.batch(vars(replay.sample(32, np.random.default_rng(1))))
    assert agent.update([batch])["actor_loss"].item() == copy.update([batch])["actor_loss"].item()


def test_bc_weight_pulls_the_actor_to_the_demonstrated_rows_only_when_set(
    layout, small_network, observations
):
    batch_rows = filled_replay(layout, observations).sample(32, np.random.default_rng(1))

    def clone_error(bc_weight, demonstrated):
        agent = agent_of(layout, small_network("mlp"), bc_weight=bc_weight)
        batch = agent.batch(vars(batch_rows))
        for _ in range(30):
            agent.update([batch], demonstrated)
        demonstrated_rows = agent.batch({k: v[:16] for k, v in vars(batch_rows).items()})
        with torch.no_grad():
            return agent.bc_loss(demonstrated_rows).item()

    plain = clone_error(0.0, 16)
    # the untrained critics' values are small, so a large weight is needed for a strong pull
    assert clone_error(100.0, 16) < 0.9 * plain
    assert clone_error(100.0, 0) == plain  # no demonstration rows: plain DroQ
    with pytest.raises(ConfigError, match="bc_weight"):
        DroQConfig(bc_weight=-1.0)


def test_anchor_weight_pulls_every_row_s_deterministic_action_towards_zero(
    layout, small_network, observations
):
    batch_rows = filled_replay(layout, observations).sample(32, np.random.default_rng(1))

    def action_size(anchor_weight):
        agent = agent_of(layout, small_network("mlp"), anchor_weight=anchor_weight)
        batch = agent.batch(vars(batch_rows))
        for _ in range(30):
            agent.update([batch])
        with torch.no_grad():
            return agent.actor.mode(batch.obs).square().mean().item()

    plain = action_size(0.0)
    assert action_size(100.0) < 0.5 * plain
    with pytest.raises(ConfigError, match="anchor_weight"):
        DroQConfig(anchor_weight=-1.0)


def test_actor_delay_steps_the_critics_alone_first_and_resumes_its_clock(
    layout, small_network, observations
):
    batch_rows = filled_replay(layout, observations).sample(32, np.random.default_rng(1))
    agent = agent_of(layout, small_network("mlp"), actor_delay=3)
    batch = agent.batch(vars(batch_rows))
    actor = [p.detach().clone() for p in agent.actor.parameters()]
    alpha = agent.log_alpha.item()
    for _ in range(3):
        assert set(agent.update([batch])) == {"critic_loss", "q"}
    assert all(torch.equal(a, p) for a, p in zip(actor, agent.actor.parameters()))
    assert agent.log_alpha.item() == alpha
    restored = agent_of(layout, small_network("mlp"), actor_delay=3)
    restored.load_state_dict(agent.state_dict())
    assert "actor_loss" in restored.update([batch])  # the fourth update steps the actor
    assert not all(torch.equal(a, p) for a, p in zip(actor, restored.actor.parameters()))


def test_the_critic_target_is_the_entropy_backed_minimum_discounted_by_termination_only(
    layout, small_network, observations
):
    agent = agent_of(layout, small_network("mlp", critic_dropout=0.0), gamma=0.9)
    with torch.no_grad():
        agent.log_alpha.fill_(math.log(0.5))
        for parameter in agent.target_critics.parameters():  # Q'_i = its head's bias
            parameter.zero_()
        agent.target_critics.head.bias[:, 0, 0] = torch.tensor([3.0, -1.0])
    obs = torch.from_numpy(observations(layout, 8, seed=4))
    batch = Batch(
        obs=obs[:4],
        action=torch.zeros(4, 45),
        reward=torch.tensor([1.0, 2.0, 3.0, 4.0]),
        discount=torch.tensor([1.0, 1.0, 0.0, 0.0]),  # truncated (bootstraps), terminated
        next_obs=obs[4:],
    )
    state = agent.generator.get_state()
    target = agent.critic_target(batch, torch.Generator().set_state(state))
    with torch.no_grad():
        _, log_prob = agent.actor.sample(batch.next_obs, torch.Generator().set_state(state))
    expected = [
        r + 0.9 * d * (-1.0 - 0.5 * lp)
        for r, d, lp in zip([1, 2, 3, 4], [1, 1, 0, 0], log_prob.tolist())
    ]
    assert target.tolist() == pytest.approx(expected, rel=1e-6)
    assert target[2:].tolist() == [3.0, 4.0]


def test_a_utd_ratio_of_three_makes_three_critic_steps_and_one_actor_and_temperature_step(
    layout, small_network, observations
):
    agent = agent_of(layout, small_network("rnn"), utd_ratio=3)
    replay, rng = filled_replay(layout, observations), np.random.default_rng(0)
    batches = [agent.batch(vars(replay.sample(32, rng))) for _ in range(3)]
    steps = {}
    for name in ("critic_optimizer", "actor_optimizer", "temperature_optimizer"):
        optimizer = getattr(agent, name)
        optimizer.step = mock.Mock(wraps=optimizer.step)
        steps[name] = optimizer.step
    agent.update(batches)
    assert [step.call_count for step in steps.values()] == [3, 1, 1]
    with pytest.raises(ValueError, match="utd_ratio 3"):
        agent.update(batches[:1])


def _reference_bench():
    path = Path(__file__).resolve().parents[4] / "bench" / "learner_throughput.py"
    if not path.is_file():
        pytest.skip("bench/learner_throughput.py is not in this tree")
    spec = importlib.util.spec_from_file_location("learner_throughput", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("encoder", ["mlp", "rnn", "gru", "lstm", "attention"])
def test_one_update_equals_the_reference_update_of_separate_critics(
    layout, encoder, small_network, observations
):
    # float64, so the comparison sees the algorithm and not float32 rounding, which Adam's
    # first step amplifies for gradients near its eps
    bench = _reference_bench()
    network = small_network(encoder, critic_dropout=0.0)  # the ensemble draws masks its own way
    agent = agent_of(layout, network)
    for module in (agent.actor, agent.critics, agent.target_critics):
        module.double()
    agent.log_alpha.data = agent.log_alpha.data.double()
    reference = bench.ReferenceDroQ(agent, network, layout)
    replay, rng = filled_replay(layout, observations), np.random.default_rng(2)
    for _ in range(3):  # past Adam's first step, whose size hardly depends on the gradient's
        rows = vars(replay.sample(32, rng))
        batch = agent.batch({name: value.astype(np.float64) for name, value in rows.items()})
        ours, theirs = agent.update([batch]), reference.update(batch)
    assert ours["critic_loss"].item() == pytest.approx(theirs["critic_loss"].item(), abs=1e-6)
    assert ours["actor_loss"].item() == pytest.approx(theirs["actor_loss"].item(), abs=1e-6)
    pairs = list(zip(agent.actor.parameters(), reference.actor.parameters()))
    for ensemble, members in ((agent.critics, reference.critics),
                              (agent.target_critics, reference.target_critics)):  # fmt: skip
        for index, member in enumerate(members):
            unstacked = bench.member_critic(ensemble, index, layout, network)
            pairs += zip(unstacked.parameters(), member.parameters())
    assert max((ours - theirs).abs().max().item() for ours, theirs in pairs) < 1e-6
    assert agent.log_alpha.item() == pytest.approx(reference.log_alpha.item(), abs=1e-9)


def test_a_learner_state_of_per_critic_modules_is_refused(layout, small_network):
    agent = agent_of(layout, small_network("mlp"))
    state = agent.state_dict()
    del state["critic_layout"]
    with pytest.raises(ValueError, match="one module per critic"):
        agent.load_state_dict(state)


def test_the_compiled_update_gives_the_eager_updates_numbers(layout, small_network, observations):
    # dropout on, bc_weight on: every branch of the losses, compiled
    network = small_network("mlp")
    eager = agent_of(layout, network, bc_weight=0.4)
    compiled = agent_of(layout, network, bc_weight=0.4, compile=True)
    replay, rng = filled_replay(layout, observations), np.random.default_rng(3)
    for _ in range(3):
        batch = eager.batch(vars(replay.sample(32, rng)))
        ours, theirs = compiled.update([batch], demonstrated=8), eager.update([batch], 8)
        for name, value in theirs.items():
            assert ours[name].item() == pytest.approx(value.item(), rel=1e-5, abs=1e-5), name
    modules = (compiled.actor, compiled.critics, compiled.target_critics)
    references = (eager.actor, eager.critics, eager.target_critics)
    for module, reference in zip(modules, references):
        for ours, theirs in zip(module.parameters(), reference.parameters()):
            assert (ours - theirs).abs().max().item() < 1e-5


def test_compile_without_a_cxx_compiler_is_refused_by_name(layout, small_network):
    with mock.patch("piano_policy.droq.shutil.which", return_value=None):
        with pytest.raises(ConfigError, match="torch.compile needs a C\\+\\+ compiler"):
            agent_of(layout, small_network("mlp"), compile=True)

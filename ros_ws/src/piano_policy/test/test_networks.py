import math

import numpy as np
import pytest
import torch

from piano_policy.config import ConfigError
from piano_policy.layout import LayoutError, ObservationLayout
from piano_policy.networks import (
    NetworkConfig,
    RecurrentEncoder,
    RecurrentEnsemble,
    StackedLinear,
    build_actor,
    build_critics,
    dropped_positions,
    split,
    zero_at_,
)

ENCODERS = ("mlp", "rnn", "gru", "lstm", "attention")


def test_layout_of_the_piano_space_is_sorted_with_a_goal_window_of_eleven_frames(
    layout, piano_layout
):
    assert layout.size == 1130
    assert [name for name, _ in layout.parts] == sorted(name for name, _ in layout.parts)
    assert layout.num_frames == 11 and layout.static_size == 1130 - 979
    assert piano_layout(action_reward=True).size == 1176


def test_split_gives_frames_in_time_order_and_the_rest_in_flat_order(layout):
    flat = torch.arange(2 * layout.size, dtype=torch.float32).reshape(2, layout.size)
    frames, static = split(layout, flat)
    goal = layout.slices["goal"]
    assert frames.shape == (2, 11, 89)
    assert torch.equal(frames[1, 3], flat[1, goal.start + 3 * 89 : goal.start + 4 * 89])
    rest = [flat[:, layout.slices[name]] for name, _ in layout.parts if name != "goal"]
    assert torch.equal(static, torch.cat(rest, dim=1))


def test_layout_rejects_a_goal_that_is_not_whole_frames_and_wrong_observations(layout):
    with pytest.raises(LayoutError, match="multiple of 89"):
        ObservationLayout((("goal", 100),))
    with pytest.raises(LayoutError, match="does not fit"):
        layout.check(np.zeros(1129))


@pytest.mark.parametrize("encoder", ENCODERS)
def test_actor_and_critic_shapes_for_every_encoder(layout, encoder, small_network, observations):
    generator = torch.Generator().manual_seed(0)
    actor = build_actor(layout, small_network(encoder), 45, generator)
    critics = build_critics(layout, small_network(encoder), 45, 2, generator)
    obs = torch.from_numpy(observations(layout, 5, seed=1))
    mean, log_std = actor(obs)
    action, log_prob = actor.sample(obs, generator)
    assert mean.shape == log_std.shape == action.shape == (5, 45)
    assert log_prob.shape == (5,) and torch.isfinite(log_prob).all()
    assert action.abs().max() <= 1.0 and actor.mode(obs).abs().max() <= 1.0
    assert critics(obs, action).shape == (2, 5)


@pytest.mark.parametrize("encoder", ENCODERS)
def test_weights_are_xavier_uniform_and_biases_zero(layout, encoder, small_network):
    generator = torch.Generator().manual_seed(0)
    networks = [
        build_actor(layout, small_network(encoder), 45, generator),
        build_critics(layout, small_network(encoder), 45, 2, generator),
    ]
    checked = 0
    for network in networks:
        for module in network.modules():
            params = dict(module.named_parameters(recurse=False))
            if isinstance(module, (torch.nn.Linear, torch.nn.RNNBase)):
                weights = [p for n, p in params.items() if n.startswith("weight")]
                biases = [p for n, p in params.items() if n.startswith("bias")]
            elif isinstance(module, torch.nn.MultiheadAttention):
                weights, biases = [params["in_proj_weight"]], [params["in_proj_bias"]]
            elif isinstance(module, StackedLinear):  # each member's (in, out) has Xavier's bound
                weights, biases = [w.T for w in params["weight"]], [params["bias"]]
            else:
                continue
            for weight in weights:
                fan_out, fan_in = weight.shape
                bound = math.sqrt(6.0 / (fan_in + fan_out))
                assert weight.abs().max() <= bound
                if weight.numel() >= 500:  # uniform on [-b, b] has std b / sqrt(3)
                    assert weight.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.1)
                checked += 1
            for bias in biases:
                assert not bias.any()
    assert checked >= 6


def test_log_prob_is_the_tanh_gaussian_density_and_log_std_is_clipped(
    layout, small_network, observations
):
    actor = build_actor(layout, small_network("rnn"), 45, torch.Generator().manual_seed(0))
    obs = torch.from_numpy(observations(layout, 4, seed=2))
    action, log_prob = actor.sample(obs, torch.Generator().manual_seed(7))
    mean, log_std = actor(obs)
    noise = torch.randn(mean.shape, generator=torch.Generator().manual_seed(7))
    pre_tanh = mean + noise * log_std.exp()
    expected = torch.distributions.Normal(mean, log_std.exp()).log_prob(pre_tanh) - torch.log(
        1 - torch.tanh(pre_tanh) ** 2
    )
    assert torch.allclose(action, torch.tanh(pre_tanh))
    assert torch.allclose(log_prob, expected.sum(-1), rtol=1e-4, atol=1e-3)
    with torch.no_grad():
        actor.log_std.bias.fill_(100.0)
        assert torch.equal(actor(obs)[1], torch.full((4, 45), 2.0))
        actor.log_std.bias.fill_(-100.0)
        assert torch.equal(actor(obs)[1], torch.full((4, 45), -20.0))


def test_the_critic_reads_the_action_and_the_sequence_encoder_reads_the_goal(
    layout, small_network, observations
):
    generator = torch.Generator().manual_seed(0)
    critic = build_critics(layout, small_network("rnn"), 45, 2, generator)
    obs = torch.from_numpy(observations(layout, 3, seed=3))
    action = torch.zeros(3, 45)
    other_goal = obs.clone()
    other_goal[:, layout.slices["goal"]] = 1.0 - other_goal[:, layout.slices["goal"]]
    assert not torch.allclose(critic(obs, action), critic(obs, action + 0.5))
    assert not torch.allclose(critic(obs, action), critic(other_goal, action))


def test_sequence_encoders_need_a_goal_and_configs_are_checked():
    flat = ObservationLayout((("observation", 3),))
    with pytest.raises(ConfigError, match="--encoder mlp"):
        build_actor(flat, NetworkConfig(encoder="rnn"), 1, torch.Generator())
    with pytest.raises(ConfigError, match="unknown encoder"):
        NetworkConfig(encoder="cnn")
    with pytest.raises(ConfigError, match="critic_dropout"):
        NetworkConfig(critic_dropout=1.0)


def test_same_generator_seed_gives_the_same_weights_whatever_the_global_rng(layout, small_network):
    first = build_actor(layout, small_network("gru"), 45, torch.Generator().manual_seed(5))
    torch.manual_seed(123)
    second = build_actor(layout, small_network("gru"), 45, torch.Generator().manual_seed(5))
    for a, b in zip(first.state_dict().values(), second.state_dict().values()):
        assert torch.equal(a, b)


@pytest.mark.parametrize("cell", ["rnn", "gru", "lstm"])
def test_a_recurrent_ensemble_member_is_torch_s_cell_in_value_and_gradient(cell):
    torch.manual_seed(0)
    ensemble = RecurrentEnsemble(cell, 2, 7, 5).double()
    for parameter in ensemble.parameters():
        torch.nn.init.normal_(parameter, std=0.5)
    frames = torch.randn(3, 4, 7, dtype=torch.float64)
    weights = torch.randn(2, 3, 5, dtype=torch.float64)
    (ensemble(frames) * weights).sum().backward()
    for index in range(2):
        member = {"rnn": torch.nn.RNN, "gru": torch.nn.GRU, "lstm": torch.nn.LSTM}[cell](
            7, 5, batch_first=True
        ).double()
        with torch.no_grad():
            member.weight_ih_l0.copy_(ensemble.input.weight[index].T)
            member.bias_ih_l0.copy_(ensemble.input.bias[index, 0])
            member.weight_hh_l0.copy_(ensemble.hidden.weight[index].T)
            member.bias_hh_l0.copy_(ensemble.hidden.bias[index, 0])
        hidden = member(frames)[1]
        hidden = hidden[0] if cell == "lstm" else hidden
        (hidden[-1] * weights[index]).sum().backward()
        pairs = [
            (member.weight_ih_l0.grad, ensemble.input.weight.grad[index].T),
            (member.bias_ih_l0.grad, ensemble.input.bias.grad[index, 0]),
            (member.weight_hh_l0.grad, ensemble.hidden.weight.grad[index].T),
            (member.bias_hh_l0.grad, ensemble.hidden.bias.grad[index, 0]),
        ]
        with torch.no_grad():
            assert torch.allclose(ensemble(frames)[index], hidden[-1], atol=1e-12)
        for theirs, ours in pairs:
            assert torch.allclose(ours, theirs, atol=1e-10)


def _masks(shapes, rate, generator):
    sizes = [math.prod(shape) for shape in shapes]
    positions = dropped_positions(sizes, rate, generator)
    return [zero_at_(torch.ones(shape), p) / (1 - rate) for shape, p in zip(shapes, positions)]


def test_dropout_drops_each_element_independently_at_the_rate():
    generator = torch.Generator().manual_seed(0)
    drawn = [_masks([(2, 300), (7,)], 0.3, generator) for _ in range(4000)]
    masks = torch.stack([torch.cat((first.flatten(), second)) for first, second in drawn])
    assert masks.unique().tolist() == pytest.approx([0.0, 1 / 0.7])
    dropped = (masks == 0).double()
    # each position: 4000 Bernoulli(0.3) draws, sd 0.0072; 607 positions stay within 5 sd
    assert (dropped.mean(dim=0) - 0.3).abs().max() < 0.036
    # independent within a tensor and across the tensors drawn together
    assert torch.corrcoef(dropped[:, 580:].T).fill_diagonal_(0).abs().max() < 0.08
    small = torch.stack([_masks([(256, 256)] * 3, 0.01, generator)[1] for _ in range(20)])
    assert (small == 0).double().mean().item() == pytest.approx(0.01, rel=0.05)
    assert small.mean().item() == pytest.approx(1.0, abs=0.002)


@pytest.mark.parametrize("encoder", ["mlp", "rnn"])
def test_a_training_critic_is_dropout_then_layer_norm_in_value_and_gradient(
    layout, encoder, small_network, observations
):
    """The ensemble folds the dropout's rescaling into LayerNorm's eps and drops in place;
    each member must still be Linear → Dropout (masks of the same draws) → LayerNorm (torch's
    own) → ReLU."""
    network = small_network(encoder, critic_dropout=0.1)
    critics = build_critics(layout, network, 4, 2, torch.Generator().manual_seed(0)).double()
    critics.train()
    obs = torch.as_tensor(observations(layout, 8, 0), dtype=torch.float64)
    action = torch.rand(8, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    action.requires_grad_(True)
    ours = critics(obs, action, torch.Generator().manual_seed(2))
    (grad_ours,) = torch.autograd.grad(ours.sum(), action)

    shapes = [(2, 8, linear.weight.shape[-1]) for linear in critics.linears]
    masks = _masks(shapes, 0.1, torch.Generator().manual_seed(2))
    features = critics.features(obs)
    if features.dim() == 2:
        features = features.expand(2, *features.shape)
    x = torch.cat((features, action.expand(2, *action.shape)), dim=-1)
    for index, linear in enumerate(critics.linears):
        x = linear(x)
        x = x * masks[index].double()
        norm = torch.nn.functional.layer_norm(x, x.shape[-1:])
        x = torch.relu(norm * critics.norm_scales[index] + critics.norm_shifts[index])
    theirs = critics.head(x).squeeze(-1)
    (grad_theirs,) = torch.autograd.grad(theirs.sum(), action)
    assert torch.allclose(ours, theirs, atol=1e-12)
    assert torch.allclose(grad_ours, grad_theirs, atol=1e-12)


def test_the_actor_s_elman_encoder_on_a_batch_is_torch_s_rnn_in_value_and_gradient():
    torch.manual_seed(0)
    encoder = RecurrentEncoder("rnn", 7, 5).double()
    frames = torch.randn(4, 3, 7, dtype=torch.float64)
    weights = torch.randn(4, 5, dtype=torch.float64)
    (encoder(frames) * weights).sum().backward()
    ours = [parameter.grad.clone() for parameter in encoder.parameters()]
    encoder.zero_grad()
    _, hidden = encoder.rnn(frames)  # torch's own loop
    (hidden[-1] * weights).sum().backward()
    with torch.no_grad():
        assert torch.allclose(encoder(frames), hidden[-1], atol=1e-12)
        assert torch.allclose(encoder(frames[:1]), hidden[-1][:1], atol=1e-12)  # torch's path
    for mine, theirs in zip(ours, (parameter.grad for parameter in encoder.parameters())):
        assert torch.allclose(mine, theirs, atol=1e-10)

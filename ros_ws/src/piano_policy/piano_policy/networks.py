"""Actor and critic networks; one config field, ``encoder``, picks the observation encoder.

- ``mlp``: RoboPianist's baseline; the flat observation goes straight into the MLP.
- ``rnn``: the seed paper's RNN-MLP; an Elman RNN reads the (L+1) goal frames in time order and
  its final hidden state, joined with the static part, feeds the MLP.
- ``gru``, ``lstm``: the same with a gated cell.
- ``attention``: a small pre-norm transformer encoder over the frames, mean-pooled.

The actor is a tanh-squashed diagonal Gaussian with a state-dependent log-std; a critic is
Q(s, a) with the action joined after the encoder (to the flat observation for ``mlp``), its
hidden layers Linear → Dropout → LayerNorm → activation as in DroQ. The critics are one
:class:`CriticEnsemble`: stacked weights, batched matrix products, so the ensemble costs about
one critic's count of operations. All Linear, RNN and attention projection weights are
Xavier-uniform and their biases zero.
"""

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from piano_policy.config import ConfigError
from piano_policy.layout import GOAL, LayoutError, ObservationLayout

Encoder = Literal["mlp", "rnn", "gru", "lstm", "attention"]
Activation = Literal["relu", "gelu"]
_RECURRENT = {"rnn": nn.RNN, "gru": nn.GRU, "lstm": nn.LSTM}
ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU}
LAYER_NORM_EPS = 1e-5  # torch's and flax's default


@dataclass(frozen=True)
class NetworkConfig:
    """The architecture of the actor and the critics (saved in every checkpoint)."""

    encoder: Encoder = "rnn"
    """observation encoder: mlp (RoboPianist), rnn (the seed's RNN-MLP), gru, lstm, attention"""
    hidden_dims: tuple[int, ...] = (256, 256, 256)
    """sizes of the MLP hidden layers of the actor and of each critic"""
    activation: Activation = "relu"
    """activation of the hidden layers (relu as the seed; gelu as robopianist-rl)"""
    recurrent_size: int = 256
    """hidden state size of the rnn, gru and lstm encoders"""
    attention_size: int = 64
    """model width (d_model) of the attention encoder"""
    attention_layers: int = 2
    """transformer layers of the attention encoder"""
    attention_heads: int = 4
    """attention heads per layer"""
    critic_dropout: float = 0.01
    """dropout rate after each critic hidden Linear (DroQ)"""
    critic_layer_norm: bool = True
    """LayerNorm after each critic hidden dropout (DroQ)"""
    log_std_min: float = -20.0
    """lower clip of the actor's log-std"""
    log_std_max: float = 2.0
    """upper clip of the actor's log-std"""

    def __post_init__(self):
        if self.encoder not in ("mlp", *_RECURRENT, "attention"):
            raise ConfigError(f"unknown encoder {self.encoder!r}")
        if self.activation not in ACTIVATIONS:
            raise ConfigError(f"unknown activation {self.activation!r}")
        sizes = (*self.hidden_dims, self.recurrent_size, self.attention_size)
        if not self.hidden_dims or min(sizes) < 1:
            raise ConfigError(f"layer sizes must be positive, got {sizes}")
        if self.attention_layers < 1 or self.attention_size % max(self.attention_heads, 1):
            raise ConfigError(
                f"attention needs >= 1 layer and a width ({self.attention_size}) divisible by "
                f"the heads ({self.attention_heads})"
            )
        if not 0.0 <= self.critic_dropout < 1.0:
            raise ConfigError(f"critic_dropout must be in [0, 1), got {self.critic_dropout}")
        if self.log_std_min >= self.log_std_max:
            raise ConfigError("log_std_min must be below log_std_max")


class RecurrentEncoder(nn.Module):
    """An RNN, GRU or LSTM over the goal frames; its final hidden state is the feature."""

    def __init__(self, cell: str, frame_size: int, hidden_size: int):
        super().__init__()
        self.rnn = _RECURRENT[cell](frame_size, hidden_size, batch_first=True)
        self.out_size = hidden_size

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        if isinstance(self.rnn, nn.RNN) and frames.shape[0] > 1:
            return self.elman(frames)
        _, hidden = self.rnn(frames)
        if isinstance(hidden, tuple):  # LSTM: (h, c)
            hidden = hidden[0]
        return hidden[-1]

    def elman(self, frames: torch.Tensor) -> torch.Tensor:
        """The Elman RNN's final state through :class:`_ElmanRecurrence` on the module's own
        weights: the same numbers as ``self.rnn``, faster for a batch (for one observation
        torch's own loop has less overhead)."""
        rnn = self.rnn
        return _ElmanRecurrence.apply(
            frames.transpose(0, 1),
            rnn.weight_ih_l0.T.unsqueeze(0),
            (rnn.bias_ih_l0 + rnn.bias_hh_l0).view(1, 1, -1),
            rnn.weight_hh_l0.T.unsqueeze(0),
        )[0]


class AttentionEncoder(nn.Module):
    """A pre-norm transformer encoder over the embedded frames plus a learned position."""

    def __init__(self, frame_size: int, num_frames: int, config: NetworkConfig):
        super().__init__()
        width = config.attention_size
        self.embed = nn.Linear(frame_size, width)
        self.position = nn.Parameter(torch.zeros(num_frames, width))
        layer = nn.TransformerEncoderLayer(
            width,
            config.attention_heads,
            dim_feedforward=2 * width,
            dropout=0.0,
            activation=config.activation,
            batch_first=True,
            norm_first=True,
        )
        self.encoder = nn.TransformerEncoder(
            layer, config.attention_layers, enable_nested_tensor=False
        )
        self.norm = nn.LayerNorm(width)
        self.out_size = width

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        tokens = self.encoder(self.embed(frames) + self.position)
        return self.norm(tokens.mean(dim=1))


class ObservationEncoder(nn.Module):
    """Flat observation (B, D) → features (B, F) for the MLP that follows."""

    def __init__(self, layout: ObservationLayout, config: NetworkConfig):
        super().__init__()
        self.layout = layout
        if config.encoder == "mlp":
            self.sequence = None
            self.out_size = layout.size
            return
        _check_goal(layout, config)
        if config.encoder == "attention":
            self.sequence = AttentionEncoder(layout.frame_size, layout.num_frames, config)
        else:
            self.sequence = RecurrentEncoder(
                config.encoder, layout.frame_size, config.recurrent_size
            )
        self.out_size = self.sequence.out_size + layout.static_size

    def forward(self, flat: torch.Tensor) -> torch.Tensor:
        if self.sequence is None:
            return flat
        frames, static = split(self.layout, flat)
        return torch.cat((self.sequence(frames), static), dim=1)


def _check_goal(layout: ObservationLayout, config: NetworkConfig) -> None:
    if not layout.has_goal:
        raise ConfigError(
            f"encoder {config.encoder!r} reads the goal window, but the observation has no "
            f"'goal' part ({layout.describe()}); use --encoder mlp"
        )


def split(layout: ObservationLayout, flat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(goal frames (B, L+1, F) in time order, static part (B, S)) of flat observations (B, D).

    Raises:
        LayoutError: the layout has no goal part.
    """
    if not layout.has_goal:
        raise LayoutError(f"the observation has no {GOAL!r} part: {layout.describe()}")
    goal = layout.slices[GOAL]
    frames = flat[:, goal].reshape(flat.shape[0], layout.num_frames, layout.frame_size)
    static = torch.cat((flat[:, : goal.start], flat[:, goal.stop :]), dim=1)
    return frames, static


class Actor(nn.Module):
    """Tanh-squashed diagonal Gaussian policy π(a | s) on canonical actions in [-1, 1]."""

    def __init__(self, layout: ObservationLayout, config: NetworkConfig, action_dim: int):
        super().__init__()
        self.config = config
        self.encoder = ObservationEncoder(layout, config)
        layers, width = [], self.encoder.out_size
        for size in config.hidden_dims:
            layers += [nn.Linear(width, size), ACTIVATIONS[config.activation]()]
            width = size
        self.trunk = nn.Sequential(*layers)
        self.mean = nn.Linear(width, action_dim)
        self.log_std = nn.Linear(width, action_dim)

    def forward(self, flat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, clipped log-std) of the pre-tanh Gaussian."""
        hidden = self.trunk(self.encoder(flat))
        log_std = self.log_std(hidden).clamp(self.config.log_std_min, self.config.log_std_max)
        return self.mean(hidden), log_std

    def sample(
        self, flat: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability (B,)."""
        action, log_prob, _ = self.sample_with_mode(flat, generator)
        return action, log_prob

    def sample_with_mode(
        self, flat: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``sample``'s action and log-probability, and ``mode``'s action, of one forward pass."""
        mean, log_std = self(flat)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        pre_tanh = mean + noise * log_std.exp()
        gaussian = -0.5 * noise.square() - log_std - 0.5 * math.log(2.0 * math.pi)
        # log(1 - tanh(u)^2), written to stay finite for large |u|
        squash = 2.0 * (math.log(2.0) - pre_tanh - F.softplus(-2.0 * pre_tanh))
        return torch.tanh(pre_tanh), (gaussian - squash).sum(dim=-1), torch.tanh(mean)

    def mode(self, flat: torch.Tensor) -> torch.Tensor:
        """The evaluation action tanh(mean)."""
        return torch.tanh(self(flat)[0])


def dropped_positions(
    sizes: list[int],
    rate: float,
    generator: torch.Generator | None,
    device: torch.device | str = "cpu",
) -> list[torch.Tensor]:
    """The flat positions that dropout zeroes in tensors of ``sizes`` elements: each position
    of each tensor independently with probability ``rate``, all from one stream of draws
    (the hidden layers of one forward pass draw together).

    On the CPU, where drawing one number per element is a tenth of a DroQ update at rate 0.01,
    the positions come from the geometric gaps between them (inverse CDF), about rate·n draws
    for the same Bernoulli distribution; on other devices, one uniform each.
    """
    total = sum(sizes)
    if torch.device(device).type != "cpu":
        keep = torch.rand(total, generator=generator, device=device)
        positions = (keep < rate).nonzero().squeeze(1)
    else:
        expected, last, dropped = total * rate, -1, []
        while last < total:
            count = int(expected + 6.0 * math.sqrt(expected)) + 16  # rarely more than one round
            uniform = torch.rand(count, generator=generator, dtype=torch.float64)
            gaps = torch.floor(torch.log(uniform) / math.log1p(-rate)) + 1  # P(k) = (1−p)^(k−1)·p
            found = last + torch.cumsum(gaps.clamp_(max=total + 1), dim=0).long()
            dropped.append(found)
            last = int(found[-1])
        positions = dropped[0] if len(dropped) == 1 else torch.cat(dropped)
    starts = [sum(sizes[:index]) for index in range(len(sizes))]
    bounds = torch.tensor([*starts, total], device=positions.device)
    cuts = torch.searchsorted(positions, bounds).tolist()  # the positions are increasing
    return [positions[cuts[i] : cuts[i + 1]] - starts[i] for i in range(len(sizes))]


def zero_at_(x: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
    """``x`` with the elements at these flat positions set to 0, in place."""
    return x.put_(positions, x.new_zeros(()).expand(positions.shape))


class StackedLinear(nn.Module):
    """One Linear layer of each of ``members`` networks: weight (members, in, out), bias
    (members, 1, out), applied to all members with one batched product."""

    def __init__(self, members: int, in_size: int, out_size: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_size, out_size))
        self.bias = nn.Parameter(torch.zeros(members, 1, out_size))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(members, B, out) from (members, B, in), or from (B, in) that every member reads."""
        return torch.baddbmm(self.bias, _members(x, self.weight.shape[0]), self.weight)


def _members(x: torch.Tensor, members: int) -> torch.Tensor:
    """(members, B, F): ``x`` itself, or (B, F) that every member reads, without a copy."""
    return x if x.dim() == 3 else x.expand(members, *x.shape)


def _tanh_(pre: torch.Tensor, twice_bias: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """tanh(pre + bias) into ``out`` as 2·sigmoid(2·pre + 2·bias) − 1 (``pre`` is overwritten):
    the same function to float rounding, and on the CPU about twice as fast as torch.tanh."""
    torch.sigmoid(torch.add(twice_bias, pre, alpha=2.0, out=pre), out=out)
    return torch.add(_MINUS_ONE, out, alpha=2.0, out=out)


_MINUS_ONE = torch.tensor(-1.0)  # a CPU scalar, which tensors of any device and dtype take


class _ElmanRecurrence(torch.autograd.Function):
    """The final h_T of h_t = tanh(x_t·W_x + b + h_{t-1}·W_h), h_0 = 0, for all members at once.

    The input projections of all frames are one product before the recurrence, and the weight
    gradients one product each after it; only h_{t-1}·W_h (forward) and its gradient
    (backward) run step by step. Each step's state is written in place, where autograd would
    allocate and copy several tensors per step; the first step skips h_0·W_h (0).
    """

    @staticmethod
    def forward(ctx, frames, input_weight, bias, hidden_weight):
        """frames (T, B, F) that every member reads; weights (members, in, H); bias
        (members, 1, H). Returns h_T (members, B, H)."""
        members, (steps, batch, _) = input_weight.shape[0], frames.shape
        flat = frames.reshape(steps * batch, -1)
        # the bias joins each step's activation: a bias added to the projection of all
        # frames would be one more pass over all of them
        pre = torch.bmm(_members(flat, members), input_weight)
        pre = pre.view(members, steps, batch, -1)
        hidden, twice_bias = torch.empty_like(pre), 2.0 * bias
        for step in range(steps):
            if step:
                pre[:, step].baddbmm_(hidden[:, step - 1], hidden_weight)
            _tanh_(pre[:, step], twice_bias, out=hidden[:, step])
        ctx.save_for_backward(flat, input_weight, hidden_weight, hidden)
        return hidden[:, -1]

    @staticmethod
    def backward(ctx, grad_last):
        flat, input_weight, hidden_weight, hidden = ctx.saved_tensors
        members, steps, batch, size = hidden.shape
        grads = torch.empty_like(hidden)  # dL/d(pre-activation) of every step
        carried = grad_last
        for step in reversed(range(steps)):
            state = hidden[:, step]
            torch.addcmul(carried, carried, state.square(), value=-1.0, out=grads[:, step])
            if step:
                carried = torch.bmm(grads[:, step], hidden_weight.transpose(1, 2))
        grad_bias = grads.sum(dim=(1, 2)).unsqueeze(1)
        grads_flat = grads.view(members, steps * batch, size)
        grad_input = torch.bmm(_members(flat.T, members), grads_flat)
        previous = hidden[:, :-1].reshape(members, (steps - 1) * batch, size)
        grad_hidden = torch.bmm(previous.transpose(1, 2), grads[:, 1:].reshape_as(previous))
        return None, grad_input, grad_bias, grad_hidden


class RecurrentEnsemble(nn.Module):
    """``members`` independent RNN, GRU or LSTM encoders (torch's cell equations and gate
    order) run as one, with one batched product per frame for all members and none for the
    first frame, whose previous state is 0: the Elman RNN through :class:`_ElmanRecurrence`,
    the gated cells through autograd after one input projection of every frame. Returns the
    final hidden states (members, B, H)."""

    GATES = {"rnn": 1, "gru": 3, "lstm": 4}

    def __init__(self, cell: str, members: int, frame_size: int, hidden_size: int):
        super().__init__()
        self.cell = cell
        gates = self.GATES[cell] * hidden_size
        self.input = StackedLinear(members, frame_size, gates)
        self.hidden = StackedLinear(members, hidden_size, gates)
        self.out_size = hidden_size

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        batch, steps, _ = frames.shape
        # GRU's hidden bias is inside its reset gate's product; the others' joins the input's
        bias = self.input.bias if self.cell == "gru" else self.input.bias + self.hidden.bias
        if self.cell == "rnn":
            return _ElmanRecurrence.apply(
                frames.transpose(0, 1), self.input.weight, bias, self.hidden.weight
            )
        time_major = frames.transpose(0, 1).reshape(steps * batch, -1)
        time_major = _members(time_major, self.hidden.weight.shape[0])
        projected = torch.baddbmm(bias, time_major, self.input.weight).unflatten(1, (steps, batch))
        hidden = cell = None
        for x in projected.unbind(1):
            if self.cell == "gru":
                h = self.hidden.bias if hidden is None else self.hidden(hidden)
                x_reset, x_update, x_new = x.chunk(3, dim=-1)
                h_reset, h_update, h_new = h.chunk(3, dim=-1)
                update = torch.sigmoid(x_update + h_update)
                new = torch.tanh(x_new + torch.sigmoid(x_reset + h_reset) * h_new)
                # (1 - z)·n + z·h, h_0 = 0
                hidden = (
                    new * (1.0 - update) if hidden is None else torch.lerp(new, hidden, update)
                )
            else:
                if hidden is not None:
                    x = torch.baddbmm(x, hidden, self.hidden.weight)
                gate_in, gate_forget, gate_cell, gate_out = x.chunk(4, dim=-1)
                new = torch.sigmoid(gate_in) * torch.tanh(gate_cell)
                cell = new if cell is None else torch.sigmoid(gate_forget) * cell + new
                hidden = torch.sigmoid(gate_out) * torch.tanh(cell)
        return hidden


class CriticEnsemble(nn.Module):
    """``members`` critics Q_i(s, a) evaluated together on stacked weights.

    Each member is a DroQ critic with weights of its own: its encoder, the action joined to the
    features (to the flat observation for mlp), hidden layers Linear → Dropout → LayerNorm →
    activation, a linear head. Recurrent encoders run as one :class:`RecurrentEnsemble`; the
    attention encoders, one per member, in turn. A layer's dropout masks are drawn for all
    members at once.
    """

    def __init__(
        self, layout: ObservationLayout, config: NetworkConfig, action_dim: int, members: int
    ):
        super().__init__()
        self.layout, self.num_critics, self.dropout = layout, members, config.critic_dropout
        width = layout.size
        self.recurrent, self.attention = None, None
        if config.encoder in _RECURRENT:
            _check_goal(layout, config)
            self.recurrent = RecurrentEnsemble(
                config.encoder, members, layout.frame_size, config.recurrent_size
            )
            width = self.recurrent.out_size + layout.static_size
        elif config.encoder == "attention":
            self.attention = nn.ModuleList(
                ObservationEncoder(layout, config) for _ in range(members)
            )
            width = self.attention[0].out_size
        self.linears = nn.ModuleList()
        width += action_dim
        for size in config.hidden_dims:
            self.linears.append(StackedLinear(members, width, size))
            width = size
        if config.critic_layer_norm:
            self.norm_scales = nn.ParameterList(
                torch.ones(members, 1, size) for size in config.hidden_dims
            )
            self.norm_shifts = nn.ParameterList(
                torch.zeros(members, 1, size) for size in config.hidden_dims
            )
        self.layer_norm = config.critic_layer_norm
        self.activation = ACTIVATIONS[config.activation]()
        self.head = StackedLinear(members, width, 1)

    def features(self, flat: torch.Tensor) -> torch.Tensor:
        """The encoders' outputs (members, B, F), or the flat observation (B, F) that every
        member reads (mlp); they do not depend on the action."""
        if self.recurrent is not None:
            frames, static = split(self.layout, flat)
            hidden = self.recurrent(frames)
            return torch.cat((hidden, _members(static, self.num_critics)), dim=-1)
        if self.attention is not None:
            return torch.stack([encoder(flat) for encoder in self.attention])
        return flat

    def value(
        self,
        features: torch.Tensor,
        action: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Q (members, B) from the features and the action; dropout masks from ``generator``."""
        members, first = self.num_critics, self.linears[0]
        if first.weight.requires_grad:
            # the critic step: one product, whose weight gradient is then one tensor (a split
            # weight's gradient is joined by a copy of the whole layer)
            if features.dim() == 3:
                action = _members(action, members)
            x = first(torch.cat((features, action), dim=-1))
        else:
            # the actor step differentiates through the action's product alone
            weight_features, weight_action = first.weight.split(
                (features.shape[-1], action.shape[-1]), dim=1
            )
            x = torch.baddbmm(first.bias, _members(features, members), weight_features)
            x = torch.baddbmm(x, _members(action, members), weight_action)
        dropout = self.dropout if self.training else 0.0
        if dropout:
            sizes = [members * x.shape[1] * linear.weight.shape[-1] for linear in self.linears]
            drops = dropped_positions(sizes, dropout, generator, x.device)
        for index, linear in enumerate(self.linears):
            if index:
                x = linear(x)
            if dropout:  # in place: x is a product's output, which its gradient does not need
                zero_at_(x, drops[index])
                if not self.layer_norm:
                    x.mul_(1.0 / (1.0 - dropout))
            if self.layer_norm:
                # LayerNorm(c·x) with eps is LayerNorm(x) with eps / c²: the dropout's rescaling
                # by c = 1 / (1 − rate) goes into eps instead of a pass over x
                eps = LAYER_NORM_EPS * (1.0 - dropout) ** 2
                x = torch.addcmul(
                    self.norm_shifts[index],
                    F.layer_norm(x, x.shape[-1:], eps=eps),
                    self.norm_scales[index],
                )
            x = self.activation(x)
        # the head's one output as a product and a sum: a batched product of one column is
        # about three times slower on the CPU, forward and backward
        q = (x * self.head.weight.transpose(1, 2)).sum(dim=-1)
        return q + self.head.bias.squeeze(-1)

    def forward(
        self, flat: torch.Tensor, action: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        return self.value(self.features(flat), action, generator)


def initialize(module: nn.Module, generator: torch.Generator) -> None:
    """Xavier-uniform weights and zero biases for every Linear (stacked ones per member), RNN and
    attention projection.

    The position embedding of the attention encoder gets N(0, 0.02²); LayerNorms keep (1, 0).
    """
    with torch.no_grad():
        for child in module.modules():
            if isinstance(child, nn.Linear):
                nn.init.xavier_uniform_(child.weight, generator=generator)
                if child.bias is not None:
                    child.bias.zero_()
            elif isinstance(child, nn.RNNBase):
                for name, parameter in child.named_parameters():
                    if name.startswith("weight"):
                        nn.init.xavier_uniform_(parameter, generator=generator)
                    else:
                        parameter.zero_()
            elif isinstance(child, nn.MultiheadAttention):
                nn.init.xavier_uniform_(child.in_proj_weight, generator=generator)
                child.in_proj_bias.zero_()
            elif isinstance(child, StackedLinear):  # Xavier bound of each member's (in, out)
                bound = math.sqrt(6.0 / sum(child.weight.shape[1:]))
                child.weight.uniform_(-bound, bound, generator=generator)
                child.bias.zero_()
            elif isinstance(child, AttentionEncoder):
                nn.init.normal_(child.position, std=0.02, generator=generator)


def build_actor(
    layout: ObservationLayout, config: NetworkConfig, action_dim: int, generator: torch.Generator
) -> Actor:
    """An initialised actor; its weights depend only on ``generator``."""
    with torch.random.fork_rng(devices=[]):  # default init must not advance the global RNG
        actor = Actor(layout, config, action_dim)
    initialize(actor, generator)
    return actor


def build_critics(
    layout: ObservationLayout,
    config: NetworkConfig,
    action_dim: int,
    num_critics: int,
    generator: torch.Generator,
) -> CriticEnsemble:
    """An initialised ensemble of ``num_critics`` critics; its weights depend only on
    ``generator``."""
    with torch.random.fork_rng(devices=[]):
        critics = CriticEnsemble(layout, config, action_dim, num_critics)
    initialize(critics, generator)
    return critics

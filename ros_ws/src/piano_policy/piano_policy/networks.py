"""Actor and critic networks; one config field, ``encoder``, picks the observation encoder.

- ``mlp``: RoboPianist's baseline; the flat observation goes straight into the MLP.
- ``rnn``: the seed paper's RNN-MLP; an Elman RNN reads the (L+1) goal frames in time order and
  its final hidden state, joined with the static part, feeds the MLP.
- ``gru``, ``lstm``: the same with a gated cell.
- ``attention``: a small pre-norm transformer encoder over the frames, mean-pooled.

The actor is a tanh-squashed diagonal Gaussian with a state-dependent log-std; the critic is
Q(s, a) with the action joined after the encoder (to the flat observation for ``mlp``), its
hidden layers Linear → Dropout → LayerNorm → activation as in DroQ. All Linear, RNN and
attention projection weights are Xavier-uniform and their biases zero.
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
_ACTIVATIONS = {"relu": nn.ReLU, "gelu": nn.GELU}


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
        if self.activation not in _ACTIVATIONS:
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


class GeneratorDropout(nn.Module):
    """Dropout whose mask comes from an explicit generator, so updates replay from a seed."""

    def __init__(self, rate: float):
        super().__init__()
        self.rate = rate

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        if not self.training or self.rate == 0.0:
            return x
        keep = torch.rand(x.shape, generator=generator, device=x.device, dtype=x.dtype)
        return x * (keep >= self.rate) / (1.0 - self.rate)


class RecurrentEncoder(nn.Module):
    """An RNN, GRU or LSTM over the goal frames; its final hidden state is the feature."""

    def __init__(self, cell: str, frame_size: int, hidden_size: int):
        super().__init__()
        self.rnn = _RECURRENT[cell](frame_size, hidden_size, batch_first=True)
        self.out_size = hidden_size

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        _, hidden = self.rnn(frames)
        if isinstance(hidden, tuple):  # LSTM: (h, c)
            hidden = hidden[0]
        return hidden[-1]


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
        if not layout.has_goal:
            raise ConfigError(
                f"encoder {config.encoder!r} reads the goal window, but the observation has no "
                f"'goal' part ({layout.describe()}); use --encoder mlp"
            )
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
            layers += [nn.Linear(width, size), _ACTIVATIONS[config.activation]()]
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


class Critic(nn.Module):
    """Q(s, a); the action joins the encoder's features (the flat observation for mlp)."""

    def __init__(self, layout: ObservationLayout, config: NetworkConfig, action_dim: int):
        super().__init__()
        self.encoder = ObservationEncoder(layout, config)
        self.linears, self.dropouts, self.norms = nn.ModuleList(), nn.ModuleList(), nn.ModuleList()
        width = self.encoder.out_size + action_dim
        for size in config.hidden_dims:
            self.linears.append(nn.Linear(width, size))
            self.dropouts.append(GeneratorDropout(config.critic_dropout))
            self.norms.append(nn.LayerNorm(size) if config.critic_layer_norm else nn.Identity())
            width = size
        self.activation = _ACTIVATIONS[config.activation]()
        self.head = nn.Linear(width, 1)

    def features(self, flat: torch.Tensor) -> torch.Tensor:
        """The encoder's output, which does not depend on the action."""
        return self.encoder(flat)

    def value(
        self,
        features: torch.Tensor,
        action: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Q (B,) from the features and the action; dropout masks drawn from ``generator``."""
        x = torch.cat((features, action), dim=1)
        for linear, dropout, norm in zip(self.linears, self.dropouts, self.norms):
            x = self.activation(norm(dropout(linear(x), generator)))
        return self.head(x).squeeze(-1)

    def forward(
        self, flat: torch.Tensor, action: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        return self.value(self.features(flat), action, generator)


def initialize(module: nn.Module, generator: torch.Generator) -> None:
    """Xavier-uniform weights and zero biases for every Linear, RNN and attention projection.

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


def build_critic(
    layout: ObservationLayout, config: NetworkConfig, action_dim: int, generator: torch.Generator
) -> Critic:
    """An initialised critic; its weights depend only on ``generator``."""
    with torch.random.fork_rng(devices=[]):
        critic = Critic(layout, config, action_dim)
    initialize(critic, generator)
    return critic

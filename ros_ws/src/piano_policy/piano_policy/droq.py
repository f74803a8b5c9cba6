"""DroQ: soft actor-critic with dropout + LayerNorm critics, as RoboPianist trains.

One update per environment step is, as robopianist-rl for ``utd_ratio`` 1 and as DroQ's
update-to-data ratio G in general:

1. G critic steps, each on a batch of its own: target r + γ·d·(min_i Q'_i(s', a') −
   α·log π(a'|s')), a' ~ π(s'), with dropout on in the target critics; loss = mean over critics
   and batch of (Q_i(s, a) − target)²; then the targets move by τ;
2. one actor step on the last batch: loss = mean(α·log π(ã|s) − mean_i Q_i(s, ã)), ã ~ π(s),
   with the updated critics (dropout on);
3. one temperature step: loss = α·(entropy − target entropy), target entropy = scale·|A|.

The critics are one :class:`~piano_policy.networks.CriticEnsemble`; the soft target update is
one fused lerp over all target tensors, and the optimisers are torch's fused Adam. With
``compile`` the critic and actor losses run through ``torch.compile`` (off by default: on this
project's 2-core CPU it compiles for minutes and gains nothing measurable, see
docs/benchmarks.md; it is there for GPUs).

Learning from demonstrations adds behaviour cloning (:meth:`DroQ.bc_update`): the squared error
of the deterministic action tanh(mean) to the demonstrated action. It is chosen over the
tanh-Gaussian log-likelihood because it trains exactly the action that is evaluated, is finite
for demonstrated actions at the bounds (the expert saturates joints), and leaves the standard
deviation, hence the exploration of the RL that follows, as it was. :meth:`DroQ.pretrain`
pairs it with a critic step on the same batch, so the critics know the demonstrations' values
when RL starts. During RL, ``bc_weight`` keeps the actor near the demonstrated actions: the
actor loss gains bc_weight · mean|Q| · (the same squared error on the batch's demonstration
rows), TD3+BC's regulariser with its normalisation by the values' scale (TD3+BC's λ = 2.5 is
bc_weight 0.4), so the pull neither vanishes nor dominates as the values grow. A residual
player's actions are corrections of the expert, whose own command is the correction 0:
``anchor_weight`` is the same pull towards 0 on every row.

All randomness of an update (actions and dropout masks) comes from the agent's own generator,
so two agents with the same seed and batches make identical updates.
"""

import copy
import math
import shutil
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from piano_policy.config import ConfigError
from piano_policy.layout import ObservationLayout
from piano_policy.networks import NetworkConfig, build_actor, build_critics
from piano_policy.policy import Policy

CRITIC_LAYOUT = "ensemble"  # how state_dict stores the critics; older checkpoints lack it


def _adam(parameters, lr: float) -> torch.optim.Adam:
    """Adam as one fused kernel per step over all tensors (torch >= 2.4 on CPU and CUDA)."""
    return torch.optim.Adam(parameters, lr=lr, fused=True)


@dataclass(frozen=True)
class DroQConfig:
    """Hyperparameters of the DroQ learner (robopianist-rl's, with the seed's discount)."""

    gamma: float = 0.84
    """discount factor (the seed's 0.84; robopianist-rl's run.sh uses 0.8)"""
    tau: float = 0.005
    """soft target update rate"""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor"""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics"""
    temperature_lr: float = 3e-4
    """Adam learning rate of log α"""
    batch_size: int = 256
    """transitions per update"""
    num_critics: int = 2
    """critics in the ensemble; the target takes their minimum"""
    initial_temperature: float = 1.0
    """initial entropy temperature α"""
    target_entropy_scale: float = -0.5
    """target entropy as a multiple of the action dimension"""
    backup_entropy: bool = True
    """subtract α·log π(a'|s') in the critic target"""
    utd_ratio: int = 1
    """DroQ's update-to-data ratio G: critic steps per environment step, each on a batch of its
    own, before the one actor and temperature step (robopianist-rl: 1; DroQ's paper: 20)"""
    bc_weight: float = 0.0
    """behaviour cloning in the actor loss on a batch's demonstration rows, times mean |Q|
    (0: plain DroQ; 0.4 is TD3+BC's)"""
    anchor_weight: float = 0.0
    """a pull of the deterministic action towards 0 on every row, times mean |Q|: for a
    residual player, behaviour cloning of the expert it corrects (0: none)"""
    actor_delay: int = 0
    """updates that step the critics alone before the actor and temperature step too, so the
    actor first follows critics that know the data's values (for a residual player: the
    expert's)"""
    compile: bool = False
    """run the critic and actor losses through torch.compile (the first update compiles for
    seconds to minutes; the same numbers as eager to float rounding)"""

    def __post_init__(self):
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError(f"gamma must be in [0, 1], got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            raise ConfigError(f"tau must be in (0, 1], got {self.tau}")
        if min(self.batch_size, self.num_critics, self.utd_ratio) < 1:
            raise ConfigError("batch_size, num_critics and utd_ratio must be >= 1")
        if min(self.actor_lr, self.critic_lr, self.temperature_lr, self.initial_temperature) <= 0:
            raise ConfigError("learning rates and the initial temperature must be positive")
        if min(self.bc_weight, self.anchor_weight, self.actor_delay) < 0:
            raise ConfigError("bc_weight, anchor_weight and actor_delay must be >= 0")


@dataclass
class Batch:
    """Transitions on the agent's device.

    Attributes:
        obs: (B, D) observations.
        action: (B, A) canonical actions.
        reward: (B,) rewards.
        discount: (B,) discounts (0 after a termination).
        next_obs: (B, D) next observations.
    """

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    discount: torch.Tensor
    next_obs: torch.Tensor


def imitation_error(actions: torch.Tensor, demonstrated: torch.Tensor) -> torch.Tensor:
    """Mean over rows and action dimensions of (action − demonstrated action)²."""
    return (actions - demonstrated).square().mean()


def check_compiler(device: torch.device) -> None:
    """Raises ConfigError where torch.compile cannot build its kernels: on the CPU it needs a
    C++ compiler."""
    if device.type == "cpu" and not any(shutil.which(c) for c in ("g++", "c++", "clang++")):
        raise ConfigError(
            "compile: torch.compile needs a C++ compiler (g++, c++ or clang++) on PATH to build "
            "its CPU kernels, and there is none; install one or leave compile off"
        )


class DroQ:
    """The learner: actor, critics, target critics, temperature and their optimisers.

    Args:
        layout: the observation layout.
        action_dim: |A|.
        network: the architecture.
        config: the hyperparameters.
        seed: seeds the initial weights and the update generator.
        device: where the networks live.
    """

    def __init__(
        self,
        layout: ObservationLayout,
        action_dim: int,
        network: NetworkConfig,
        config: DroQConfig,
        seed: int,
        device: str | torch.device = "cpu",
    ):
        self.config = config
        self.device = torch.device(device)
        init = torch.Generator().manual_seed(seed)
        actor = build_actor(layout, network, action_dim, init).to(self.device)
        self.policy = Policy(layout, network, actor)
        self.critics = build_critics(layout, network, action_dim, config.num_critics, init).to(
            self.device
        )
        self.target_critics = copy.deepcopy(self.critics)
        self.target_critics.requires_grad_(False)
        self.critic_parameters = list(self.critics.parameters())
        self.target_parameters = list(self.target_critics.parameters())
        self.log_alpha = torch.tensor(
            math.log(config.initial_temperature), device=self.device, requires_grad=True
        )
        self.target_entropy = config.target_entropy_scale * action_dim
        self.actor_optimizer = _adam(actor.parameters(), config.actor_lr)
        self.critic_optimizer = _adam(self.critic_parameters, config.critic_lr)
        self.temperature_optimizer = _adam([self.log_alpha], config.temperature_lr)
        self.generator = torch.Generator(self.device).manual_seed(seed + 1)
        self.updates = 0  # calls of update (the actor_delay clock)
        # Dropout is on in every critic evaluation, target ones included (robopianist-rl).
        self.critics.train()
        self.target_critics.train()
        self._critic_loss, self._actor_loss = self.critic_loss, self.actor_loss
        if config.compile:
            check_compiler(self.device)
            self._critic_loss = torch.compile(self.critic_loss)
            self._actor_loss = torch.compile(self.actor_loss)

    @property
    def actor(self) -> torch.nn.Module:
        """The policy network."""
        return self.policy.actor

    def batch(self, arrays: dict[str, np.ndarray]) -> Batch:
        """A :class:`Batch` on the device from the replay's numpy arrays."""
        return Batch(
            **{
                name: torch.as_tensor(arrays[name], device=self.device)
                for name in Batch.__annotations__
            }
        )

    def update(self, batches: Sequence[Batch], demonstrated: int = 0) -> dict[str, torch.Tensor]:
        """The update of one environment step: a critic step on each of ``utd_ratio`` batches,
        then an actor and a temperature step on the last.

        Args:
            batches: ``utd_ratio`` batches of transitions.
            demonstrated: how many of the last batch's first rows are demonstrations (the rows
                ``bc_weight`` clones).

        Returns:
            Detached scalars on the device (no host sync): critic_loss and q (of the last
            critic step), actor_loss, temperature_loss, temperature, entropy (the last four
            once ``actor_delay`` updates have passed).

        Raises:
            ValueError: not ``utd_ratio`` batches.
        """
        if len(batches) != self.config.utd_ratio:
            raise ValueError(f"{len(batches)} batches for utd_ratio {self.config.utd_ratio}")
        for batch in batches:
            critic_loss, q = self.update_critics(batch)
        self.updates += 1
        if self.updates <= self.config.actor_delay:
            return {"critic_loss": critic_loss, "q": q}
        actor_loss, entropy = self.update_actor(batches[-1], demonstrated)
        temperature_loss = self.log_alpha.exp() * (entropy - self.target_entropy)
        self.temperature_optimizer.zero_grad(set_to_none=True)
        temperature_loss.backward()
        self.temperature_optimizer.step()
        return {
            "critic_loss": critic_loss,
            "actor_loss": actor_loss,
            "temperature_loss": temperature_loss.detach(),
            "temperature": self.log_alpha.detach().exp(),
            "entropy": entropy,
            "q": q,
        }

    def bc_loss(self, batch: Batch) -> torch.Tensor:
        """Mean over the batch and the action dimensions of (tanh(mean(s)) − a_demo)²."""
        return imitation_error(self.actor.mode(batch.obs), batch.action)

    def bc_update(self, batch: Batch) -> torch.Tensor:
        """One behaviour-cloning step of the actor on demonstrated (obs, action); returns the
        loss before the step, detached."""
        loss = self.bc_loss(batch)
        self.actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_optimizer.step()
        return loss.detach()

    def pretrain(self, batch: Batch) -> dict[str, torch.Tensor]:
        """A critic step and a behaviour-cloning step on a batch of demonstrations.

        Returns:
            Detached scalars on the device: critic_loss, q, bc_loss.
        """
        critic_loss, q = self.update_critics(batch)
        return {"critic_loss": critic_loss, "q": q, "bc_loss": self.bc_update(batch)}

    @torch.no_grad()
    def critic_target(
        self, batch: Batch, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """r + γ·d·(min_i Q'_i(s', a') − α·log π(a'|s')), a' ~ π(s'), (B,); d is 0 after a
        termination and 1 after a truncation (which bootstraps)."""
        next_action, next_log_prob = self.actor.sample(batch.next_obs, generator)
        next_q = self.target_critics(batch.next_obs, next_action, generator).min(dim=0).values
        if self.config.backup_entropy:
            next_q = next_q - self.log_alpha.exp() * next_log_prob
        return batch.reward + self.config.gamma * batch.discount * next_q

    def critic_loss(
        self, batch: Batch, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(loss, mean Q): the critics' squared error against the soft target on ``batch``."""
        target = self.critic_target(batch, generator)
        qs = self.critics(batch.obs, batch.action, generator)
        return (qs - target).square().mean(), qs.detach().mean()

    def update_critics(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """A critic step, then the soft target update; returns (loss, mean Q), detached."""
        loss, q = self._critic_loss(batch, self.generator)
        self.critic_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.target_parameters, self.critic_parameters, self.config.tau)
        return loss.detach(), q

    def actor_loss(
        self, batch: Batch, demonstrated: int = 0, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(loss, log π(ã|s) (B,)) of the actor against the current critics, which must not
        require gradients (and, with ``bc_weight``, towards the first ``demonstrated`` rows'
        actions)."""
        alpha = self.log_alpha.detach().exp()
        # The critics' encoders do not see the action, so only their MLPs need a graph.
        with torch.no_grad():
            features = self.critics.features(batch.obs)
        action, log_prob, mode = self.actor.sample_with_mode(batch.obs, generator)
        q = self.critics.value(features, action, generator).mean(dim=0)
        loss = (alpha * log_prob - q).mean()
        if self.config.bc_weight and demonstrated:
            scale = self.config.bc_weight * q.detach().abs().mean()
            demonstration = batch.action[:demonstrated]
            loss = loss + scale * imitation_error(mode[:demonstrated], demonstration)
        if self.config.anchor_weight:
            scale = self.config.anchor_weight * q.detach().abs().mean()
            loss = loss + scale * mode.square().mean()
        return loss, log_prob

    def update_actor(
        self, batch: Batch, demonstrated: int = 0
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """An actor step against the current critics (and, with ``bc_weight``, towards the
        first ``demonstrated`` rows' actions); returns (loss, entropy), detached."""
        self.critics.requires_grad_(False)  # their weights get no gradient: only the actor steps
        loss, log_prob = self._actor_loss(batch, demonstrated, self.generator)
        self.critics.requires_grad_(True)
        self.actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_optimizer.step()
        return loss.detach(), -log_prob.detach().mean()

    def state_dict(self) -> dict:
        """Everything but the actor weights (which the policy part of a checkpoint holds)."""
        return {
            "critic_layout": CRITIC_LAYOUT,
            "critics": self.critics.state_dict(),
            "target_critics": self.target_critics.state_dict(),
            "log_alpha": self.log_alpha.detach().cpu().clone(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "temperature_optimizer": self.temperature_optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict` (load the actor weights through :attr:`policy`).

        Raises:
            ValueError: the state holds the critics in another layout (one module per critic,
                as before the ensemble).
        """
        if state.get("critic_layout") != CRITIC_LAYOUT:
            raise ValueError(
                "its critics are stored one module per critic, by a version before the "
                f"stacked {CRITIC_LAYOUT!r} layout; it cannot be resumed (its actor still loads "
                "with Policy.from_checkpoint)"
            )
        self.critics.load_state_dict(state["critics"])
        self.target_critics.load_state_dict(state["target_critics"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.temperature_optimizer.load_state_dict(state["temperature_optimizer"])
        self.generator.set_state(state["generator"])
        self.updates = int(state.get("updates", 0))  # older states: no actor_delay clock

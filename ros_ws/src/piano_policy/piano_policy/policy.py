"""The deployable policy: an actor with its observation layout and architecture, and, for a
residual player, what it corrects (``piano_policy.residual``)."""

import os

import numpy as np
import torch

from piano_policy import checkpoint
from piano_policy.config import ConfigError, to_dict
from piano_policy.layout import ObservationLayout
from piano_policy.networks import Actor, NetworkConfig, build_actor
from piano_policy.residual import Residual

PIANO_ACTION_DIM = 45  # 22 right-hand, 22 left-hand actuators, then the sustain pedal


class Policy:
    """Maps flat observations to canonical actions in [-1, 1].

    Args:
        layout: the observation layout the actor reads.
        network: the actor's architecture.
        actor: the network.
        residual: set for a residual player: its actions correct the expert's command.
    """

    def __init__(
        self,
        layout: ObservationLayout,
        network: NetworkConfig,
        actor: Actor,
        residual: Residual | None = None,
    ):
        self.layout = layout
        self.network = network
        self.actor = actor
        self.residual = residual

    @classmethod
    def fresh(
        cls,
        layout: ObservationLayout,
        network: NetworkConfig,
        seed: int,
        action_dim: int = PIANO_ACTION_DIM,
        device: str | torch.device = "cpu",
    ) -> "Policy":
        """A newly initialised policy; its weights depend only on ``seed``."""
        generator = torch.Generator().manual_seed(seed)
        return cls(layout, network, build_actor(layout, network, action_dim, generator).to(device))

    @classmethod
    def from_checkpoint(
        cls,
        path: str | os.PathLike,
        layout: ObservationLayout | None = None,
        network: NetworkConfig | None = None,
        device: str | torch.device = "cpu",
        action_dim: int | None = None,
    ) -> "Policy":
        """The policy of a checkpoint (a training checkpoint or one from :meth:`save`).

        Args:
            path: the checkpoint file.
            layout: the layout of the observations that will be fed; None accepts any.
            network: the expected architecture; None accepts any.
            device: where to run the actor.
            action_dim: the expected action size; None accepts any.

        Raises:
            CheckpointError: unreadable, corrupt, or another layout, architecture or action size.
        """
        payload = checkpoint.load(path)
        saved_layout, saved_network, action_dim = checkpoint.policy_spec(
            payload, path, layout, network, action_dim
        )
        policy = cls.fresh(saved_layout, saved_network, 0, action_dim, device)
        checkpoint.load_weights(policy.actor, payload.get("actor"), path, "actor")
        if payload.get("residual") is not None:
            try:
                policy.residual = Residual.from_dict(payload["residual"])
            except (KeyError, TypeError, ValueError, ConfigError) as error:
                raise checkpoint.CheckpointError(
                    f"{path} has no valid residual description: {error}"
                ) from None
        return policy

    @property
    def action_dim(self) -> int:
        """|A|."""
        return self.actor.mean.out_features

    @property
    def device(self) -> torch.device:
        """Where the actor runs."""
        return self.actor.mean.weight.device

    def act(
        self,
        observation: np.ndarray,
        deterministic: bool = True,
        generator: torch.Generator | None = None,
    ) -> np.ndarray:
        """The action for a flat observation (D,) → (A,), or a batch (B, D) → (B, A).

        Args:
            observation: float observation(s) in the layout's flat order.
            deterministic: tanh(mean), as in evaluation; otherwise a sample.
            generator: the torch generator (on the policy's device) a sample is drawn from.

        Raises:
            LayoutError: the observation does not have the layout's size.
        """
        array = self.layout.check(observation)
        with torch.inference_mode():
            flat = torch.from_numpy(array).to(self.device)
            batch = flat if flat.ndim == 2 else flat[None]
            if deterministic:
                action = self.actor.mode(batch)
            else:
                action = self.actor.sample(batch, generator)[0]
            result = action.cpu().numpy()
        return result if array.ndim == 2 else result[0]

    def payload(self) -> dict:
        """The policy part of a checkpoint."""
        return {
            "layout": self.layout.to_dict(),
            "network": to_dict(self.network),
            "action_dim": self.action_dim,
            "actor": self.actor.state_dict(),
            "residual": None if self.residual is None else self.residual.to_dict(),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Atomically writes a policy-only checkpoint that :meth:`from_checkpoint` reads."""
        checkpoint.save(path, self.payload())

"""Learner throughput: DroQ updates/s per encoder against the reference update, actor latency,
replay bytes per transition (of the 1130-value observation, and of robopianist-rl's 1176 with
the previous action and reward).

Uses a synthetic 1130-value RoboPianist layout (L = 10, 45 actions, 3x256, 2 critics, batch
256), so no simulator is needed. The reference is the straightforward update the package had
before its critics became a stacked ensemble: one module per critic, a loop over the critics,
one soft update per tensor, for-loop Adam. The two are timed in alternating slices of one run,
so a load that drifts weighs on both. Targets: mlp and rnn speedup >= 1.3 on CPU; rnn actor
p99 <= 1 ms at batch 1 on CPU; replay <= 1 KB per transition.

    python bench/learner_throughput.py --json OUT.json [--seconds 3] [--threads 1] [--compile]

``--compile`` also times the mlp and rnn updates with ``DroQConfig(compile=True)``
(``compiled_updates_per_s``; the compilation, minutes on a CPU, is not timed).
"""

import argparse
import copy
import json
import platform
import sys
import time
import types
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from piano_policy.droq import Batch, DroQ, DroQConfig
from piano_policy.layout import ObservationLayout
from piano_policy.networks import (
    ACTIVATIONS,
    NetworkConfig,
    ObservationEncoder,
    RecurrentEncoder,
)
from piano_policy.policy import Policy
from piano_policy.replay import ReplayBuffer

ENCODERS = ("mlp", "rnn", "gru", "lstm", "attention")
REFERENCE_ENCODERS = ("mlp", "rnn")
PIANO_SIZES = {
    "fingering": 10,
    "goal": 11 * 89,
    "lh_shadow_hand/joints_pos": 26,
    "piano/state": 88,
    "piano/sustain_state": 1,
    "rh_shadow_hand/joints_pos": 26,
}
ACTION_DIM = 45
BATCH = 256
SLICE_SECONDS = 0.5


def torch_rnn_loop(self, frames: torch.Tensor) -> torch.Tensor:
    """RecurrentEncoder.forward as the reference had it: torch's own RNN/GRU/LSTM module."""
    _, hidden = self.rnn(frames)
    return (hidden[0] if isinstance(hidden, tuple) else hidden)[-1]


def with_torch_rnn_loop(module: nn.Module) -> nn.Module:
    """``module`` with its recurrent encoders running torch's own module (the package's run
    the Elman RNN of a batch through its in-place recurrence)."""
    for child in module.modules():
        if isinstance(child, RecurrentEncoder):
            child.forward = types.MethodType(torch_rnn_loop, child)
    return module


class ReferenceCritic(nn.Module):
    """One critic as its own module: encoder, Linear → Dropout → LayerNorm → activation, head."""

    def __init__(self, layout: ObservationLayout, config: NetworkConfig, action_dim: int):
        super().__init__()
        self.encoder = with_torch_rnn_loop(ObservationEncoder(layout, config))
        self.linears, self.norms = nn.ModuleList(), nn.ModuleList()
        width = self.encoder.out_size + action_dim
        for size in config.hidden_dims:
            self.linears.append(nn.Linear(width, size))
            self.norms.append(nn.LayerNorm(size) if config.critic_layer_norm else nn.Identity())
            width = size
        self.activation = ACTIVATIONS[config.activation]()
        self.head = nn.Linear(width, 1)
        self.rate = config.critic_dropout

    def value(self, features, action, generator) -> torch.Tensor:
        """Q (B,); dropout masks drawn from ``generator``, one uniform per element."""
        x = torch.cat((features, action), dim=1)
        for linear, norm in zip(self.linears, self.norms):
            x = linear(x)
            if self.rate:
                keep = torch.rand(x.shape, generator=generator, device=x.device, dtype=x.dtype)
                x = x * (keep >= self.rate) / (1.0 - self.rate)
            x = self.activation(norm(x))
        return self.head(x).squeeze(-1)


class ReferenceDroQ:
    """The reference update (utd 1, no behaviour cloning), with a copy of ``agent``'s weights,
    temperature and generator state, so both start from the same numbers: without dropout
    they make the same updates (with it, the ensemble draws its masks another way).
    """

    def __init__(self, agent: DroQ, network: NetworkConfig, layout: ObservationLayout):
        self.config = agent.config
        self.actor = with_torch_rnn_loop(copy.deepcopy(agent.actor))
        self.critics = nn.ModuleList(
            member_critic(agent.critics, index, layout, network)
            for index in range(agent.critics.num_critics)
        )
        self.target_critics = nn.ModuleList(
            member_critic(agent.target_critics, index, layout, network)
            for index in range(agent.critics.num_critics)
        ).requires_grad_(False)
        self.log_alpha = agent.log_alpha.detach().clone().requires_grad_(True)
        self.target_entropy = agent.target_entropy
        config = agent.config
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_optimizer = torch.optim.Adam(self.critics.parameters(), lr=config.critic_lr)
        self.temperature_optimizer = torch.optim.Adam([self.log_alpha], lr=config.temperature_lr)
        self.generator = torch.Generator(agent.device).set_state(agent.generator.get_state())

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        config, generator = self.config, self.generator
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(batch.next_obs, generator)
            next_q = torch.stack(
                [c.value(c.encoder(batch.next_obs), next_action, generator)
                 for c in self.target_critics]
            ).min(dim=0).values  # fmt: skip
            if config.backup_entropy:
                next_q = next_q - alpha * next_log_prob
            target = batch.reward + config.gamma * batch.discount * next_q
        qs = torch.stack(
            [c.value(c.encoder(batch.obs), batch.action, generator) for c in self.critics]
        )
        critic_loss = (qs - target).square().mean()
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()
        with torch.no_grad():
            for target_p, p in zip(self.target_critics.parameters(), self.critics.parameters()):
                target_p.lerp_(p, config.tau)

        with torch.no_grad():
            features = [c.encoder(batch.obs) for c in self.critics]
        action, log_prob = self.actor.sample(batch.obs, generator)
        self.critics.requires_grad_(False)
        q = torch.stack([c.value(f, action, generator) for c, f in zip(self.critics, features)])
        self.critics.requires_grad_(True)
        actor_loss = (alpha * log_prob - q.mean(dim=0)).mean()
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimizer.step()

        entropy = -log_prob.detach().mean()
        temperature_loss = self.log_alpha.exp() * (entropy - self.target_entropy)
        self.temperature_optimizer.zero_grad(set_to_none=True)
        temperature_loss.backward()
        self.temperature_optimizer.step()
        return {"critic_loss": critic_loss.detach(), "actor_loss": actor_loss.detach()}


def member_critic(ensemble, index, layout, network) -> ReferenceCritic:
    """Member ``index`` of a CriticEnsemble as a ReferenceCritic (nn.Linear keeps W as (out,
    in), the ensemble (members, in, out))."""
    with torch.random.fork_rng(devices=[]):
        critic = ReferenceCritic(layout, network, ACTION_DIM).to(ensemble.head.weight)
    with torch.no_grad():
        layers = [*zip(critic.linears, ensemble.linears), (critic.head, ensemble.head)]
        for linear, stacked in layers:
            linear.weight.copy_(stacked.weight[index].T)
            linear.bias.copy_(stacked.bias[index, 0])
        if network.critic_layer_norm:
            for norm, scale, shift in zip(
                critic.norms, ensemble.norm_scales, ensemble.norm_shifts
            ):
                norm.weight.copy_(scale[index, 0])
                norm.bias.copy_(shift[index, 0])
        if ensemble.recurrent is not None:
            rnn = critic.encoder.sequence.rnn
            rnn.weight_ih_l0.copy_(ensemble.recurrent.input.weight[index].T)
            rnn.bias_ih_l0.copy_(ensemble.recurrent.input.bias[index, 0])
            rnn.weight_hh_l0.copy_(ensemble.recurrent.hidden.weight[index].T)
            rnn.bias_hh_l0.copy_(ensemble.recurrent.hidden.bias[index, 0])
        if ensemble.attention is not None:
            critic.encoder.load_state_dict(ensemble.attention[index].state_dict())
    return critic


def synthetic_observations(layout: ObservationLayout, count: int, rng) -> np.ndarray:
    """Joint-like floats, with 0/1 goal and fingering parts as the env gives them."""
    obs = rng.normal(0.0, 0.5, (count, layout.size)).astype(np.float32)
    for name in ("goal", "fingering"):
        part = layout.slices[name]
        obs[:, part] = rng.random((count, part.stop - part.start)) < 0.05
    return obs


def synthetic_batch(agent: DroQ, layout: ObservationLayout, size: int, seed: int = 0) -> Batch:
    """A batch of synthetic transitions on the agent's device."""
    rng = np.random.default_rng(seed)
    return agent.batch(
        {
            "obs": synthetic_observations(layout, size, rng),
            "next_obs": synthetic_observations(layout, size, rng),
            "action": rng.uniform(-1, 1, (size, ACTION_DIM)).astype(np.float32),
            "reward": rng.random(size).astype(np.float32),
            "discount": np.ones(size, np.float32),
        }
    )


def timed_rates(updates: dict[str, Callable[[], object]], seconds: float, device) -> dict:
    """Updates/s of each callable, run in turns of SLICE_SECONDS for ``seconds`` each."""

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    counts, spent = dict.fromkeys(updates, 0), dict.fromkeys(updates, 0.0)
    for update in updates.values():
        for _ in range(2):  # warm-up: allocator, lazy inits
            update()
    while min(spent.values()) < seconds:
        for name, update in updates.items():
            sync()
            start = time.perf_counter()
            while True:
                update()
                counts[name] += 1
                if time.perf_counter() - start >= SLICE_SECONDS:
                    break
            sync()
            spent[name] += time.perf_counter() - start
    return {name: counts[name] / spent[name] for name in updates}


def update_rates(
    layout, device: torch.device, seconds: float, references: bool, compiled: bool = False
) -> dict:
    """{encoder: updates/s} of the package's update, {"reference_" + encoder: ...} and, with
    `compiled`, {"compiled_" + encoder: ...}."""
    updates = {}
    for encoder in ENCODERS:
        network = NetworkConfig(encoder=encoder)
        agent = DroQ(layout, ACTION_DIM, network, DroQConfig(), 0, device)
        batch = synthetic_batch(agent, layout, BATCH)
        updates[encoder] = lambda agent=agent, batch=batch: agent.update([batch])
        if references and encoder in REFERENCE_ENCODERS:
            reference = ReferenceDroQ(agent, network, layout)
            updates[f"reference_{encoder}"] = lambda r=reference, batch=batch: r.update(batch)
        if compiled and encoder in REFERENCE_ENCODERS:
            fast = DroQ(layout, ACTION_DIM, network, DroQConfig(compile=True), 0, device)
            updates[f"compiled_{encoder}"] = lambda fast=fast, batch=batch: fast.update([batch])
    return timed_rates(updates, seconds, device)


def inference_latency_ms(layout, encoder: str, calls: int = 2000) -> tuple[float, float]:
    """(p50, p99) of Policy.act on one observation, CPU, deterministic."""
    policy = Policy.fresh(layout, NetworkConfig(encoder=encoder), seed=0)
    obs = synthetic_observations(layout, 1, np.random.default_rng(1))[0]
    for _ in range(200):
        policy.act(obs)
    times = np.empty(calls)
    for i in range(calls):
        start = time.perf_counter()
        policy.act(obs)
        times[i] = time.perf_counter() - start
    return float(np.percentile(times, 50) * 1e3), float(np.percentile(times, 99) * 1e3)


def replay_bytes(layout, capacity: int = 20_000, piece_steps: int = 161) -> dict:
    """Bytes per transition of a full replay fed with episodes of one piece."""
    rng = np.random.default_rng(2)
    replay = ReplayBuffer(layout, ACTION_DIM, capacity)
    frames = np.zeros((piece_steps + layout.num_frames, layout.frame_size), np.float32)
    frames[:piece_steps] = rng.random((piece_steps, layout.frame_size)) < 0.05
    obs = synthetic_observations(layout, piece_steps + 1, rng)
    for t in range(piece_steps + 1):
        obs[t, layout.slices["goal"]] = frames[t : t + layout.num_frames].reshape(-1)
    action = np.zeros(ACTION_DIM, np.float32)
    while len(replay) < capacity - piece_steps - 1:
        for t in range(piece_steps):
            replay.add(0, obs[t], action, 0.0, 1.0)
        replay.close(0, obs[piece_steps])
    return {"row": replay.row_bytes, "per_transition": replay.bytes_per_transition}


def main(argv=None) -> int:
    """Measures, prints and writes the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", required=True, help="write the figures here")
    parser.add_argument("--seconds", type=float, default=3.0, help="timing per configuration")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--compile", action="store_true", help="also time compiled updates")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    layout = ObservationLayout.from_sizes(PIANO_SIZES)
    cpu = torch.device("cpu")
    rates = update_rates(layout, cpu, args.seconds, references=True, compiled=args.compile)
    result = {
        "updates_per_s": {e: rates[e] for e in ENCODERS},
        "reference_updates_per_s": {e: rates[f"reference_{e}"] for e in REFERENCE_ENCODERS},
        "mlp_speedup": rates["mlp"] / rates["reference_mlp"],
        "rnn_speedup": rates["rnn"] / rates["reference_rnn"],
        "rnn_over_mlp": rates["rnn"] / rates["mlp"],
    }
    if args.compile:
        result["compiled_updates_per_s"] = {e: rates[f"compiled_{e}"] for e in REFERENCE_ENCODERS}
    if torch.cuda.is_available():
        cuda = torch.device("cuda")
        result["updates_per_s_cuda"] = update_rates(layout, cuda, args.seconds, references=False)
        result["rnn_over_mlp_cuda"] = (
            result["updates_per_s_cuda"]["rnn"] / result["updates_per_s_cuda"]["mlp"]
        )
        result["gpu"] = torch.cuda.get_device_name(cuda)
    result["inference_p50_ms"], result["inference_p99_ms"] = inference_latency_ms(layout, "rnn")
    result["replay_bytes_per_transition"] = replay_bytes(layout)["per_transition"]
    # robopianist-rl's 1176 values: the observation with the previous action and reward
    like_peer = ObservationLayout.from_sizes({**PIANO_SIZES, "action": ACTION_DIM, "reward": 1})
    result["replay_bytes_per_transition_1176"] = replay_bytes(like_peer)["per_transition"]
    result.update(
        batch_size=BATCH,
        observation_size=layout.size,
        cpu=platform.processor() or platform.machine(),
        torch_threads=torch.get_num_threads(),
        seconds_per_configuration=args.seconds,
    )
    text = json.dumps(result, indent=2)
    print(text)
    with open(args.json, "w") as file:
        file.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

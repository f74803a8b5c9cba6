"""In-process DroQ training: ``python -m piano_policy.train --piece twinkle --encoder rnn``.

The run directory gets ``config.json``, ``metrics.csv`` (one row per evaluation),
``tensorboard/`` and ``checkpoints/last.pt`` (with its replay file ``replay-<step>.npz``, the
optimisers and every RNG state). ``--resume`` continues from ``last.pt``: the episodes that were
in progress are rebuilt by replaying their actions from their reset seeds, so a resumed run makes
the same updates as an uninterrupted one (for deterministic environments).

``--demonstrations BAG ...`` (the expert's performances of the piece, recorded by the graph)
go to a replay of their own: a fresh run first makes ``--bc-updates`` behaviour-cloning updates
on them, then every DroQ batch takes ``--demo-ratio`` of its transitions from them (RLPD);
``--bc-weight`` (with a low ``--initial-temperature``) keeps the actor near them through RL.
"""

import csv
import io
import json
import math
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from piano_eval.bag import BagError
from piano_eval.metrics import is_applicable, precision_recall_f1
from piano_policy import checkpoint
from piano_policy.checkpoint import CheckpointError
from piano_policy.config import ConfigError, from_dict, to_dict
from piano_policy.droq import Batch, DroQ, DroQConfig
from piano_policy.envs import (
    EVAL,
    PIANO,
    TRAIN,
    EnvBatch,
    EnvSpecError,
    episode_seed,
    make_env,
    parse_options,
)
from piano_policy.layout import GOAL, LayoutError
from piano_policy.networks import NetworkConfig
from piano_policy.replay import ReplayBuffer, ReplayError, Transitions, sample_mixed
from piano_policy.transitions import load_demonstrations

NUM_KEYS = 88
METRICS = (
    "step",
    "train_episode_return",
    "eval_episode_return",
    "key_precision",
    "key_recall",
    "key_f1",
    "sustain_precision",
    "sustain_recall",
    "sustain_f1",
    "critic_loss",
    "actor_loss",
    "temperature",
    "entropy",
    "q",
    "steps_per_second",
)
# Fields a resumed run may change; the others define the run and must stay.
RESUME_MAY_CHANGE = frozenset(
    {
        "steps",
        "out",
        "resume",
        "device",
        "eval_interval",
        "eval_episodes",
        "log_interval",
        "checkpoint_interval",
        "threads",
    }
)


@dataclass(frozen=True)
class TrainConfig:
    """A training run: the environment, the budget, the schedule, the learner."""

    env: str = PIANO
    """environment: piano, or gymnasium:ID (e.g. gymnasium:Pendulum-v1)"""
    piece: str = "twinkle"
    """piece of the piano env"""
    env_options: tuple[str, ...] = ()
    """KEY=VALUE options of the env factory (e.g. n_steps_lookahead=10)"""
    steps: int = 1_000_000
    """environment steps to train for (over all envs)"""
    warmup: int = 5000
    """steps of uniform random actions before the first update"""
    seed: int = 42
    """seed of the weights, the updates, the env resets and the replay sampling"""
    num_envs: int = 1
    """environments stepped together (worker processes when more than 1)"""
    eval_interval: int = 10_000
    """steps between evaluations (deterministic policy, key and pedal P/R/F1)"""
    eval_episodes: int = 1
    """episodes per evaluation"""
    log_interval: int = 1000
    """steps between training scalars in TensorBoard"""
    checkpoint_interval: int = 50_000
    """steps between checkpoints (one is also written at the end)"""
    replay_capacity: int = 1_000_000
    """transitions the replay holds"""
    out: str = "runs/train"
    """run directory"""
    resume: bool = False
    """continue the run in --out from its last checkpoint"""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """torch device; auto picks cuda when available"""
    threads: int = 0
    """CPU threads of torch (0: torch's default); 1 is fastest on a shared or small CPU"""
    demonstrations: tuple[str, ...] = ()
    """bags of the graph performing the piece (e.g. the expert's) to learn from"""
    bc_updates: int = 2000
    """behaviour-cloning updates on the demonstrations before RL (with demonstrations)"""
    demo_ratio: float = 0.5
    """share of each DroQ batch drawn from the demonstrations (with demonstrations)"""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """architecture"""
    droq: DroQConfig = field(default_factory=DroQConfig)
    """learner hyperparameters"""

    def __post_init__(self):
        positive = (
            "steps",
            "num_envs",
            "eval_interval",
            "eval_episodes",
            "log_interval",
            "checkpoint_interval",
            "replay_capacity",
        )
        for name in positive:
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.threads < 0:
            raise ConfigError(f"threads must be >= 0, got {self.threads}")
        if self.warmup < 0:
            raise ConfigError(f"warmup must be >= 0, got {self.warmup}")
        if self.bc_updates < 0:
            raise ConfigError(f"bc_updates must be >= 0, got {self.bc_updates}")
        if not 0.0 <= self.demo_ratio <= 1.0:
            raise ConfigError(f"demo_ratio must be in [0, 1], got {self.demo_ratio}")
        if self.demonstrations and self.env != PIANO:
            raise ConfigError(f"demonstrations are bags of the piano graph, not of {self.env}")


class _Means:
    """Running means of scalars, kept as device tensors so logging never waits on the GPU."""

    def __init__(self):
        self.sums: dict[str, torch.Tensor] = {}
        self.counts: dict[str, int] = {}

    def add(self, values: dict[str, torch.Tensor]) -> None:
        for name, value in values.items():
            self.sums[name] = self.sums.get(name, 0.0) + value
            self.counts[name] = self.counts.get(name, 0) + 1

    def pop(self) -> dict[str, float]:
        means = {name: float(self.sums[name]) / self.counts[name] for name in self.sums}
        self.sums, self.counts = {}, {}
        return means

    def state(self) -> dict:
        return {
            "sums": {k: torch.as_tensor(v).cpu() for k, v in self.sums.items()},
            "counts": dict(self.counts),
        }

    def restore(self, state: dict, device: torch.device) -> None:
        self.sums = {k: v.to(device) for k, v in state["sums"].items()}
        self.counts = dict(state["counts"])


def resolve_device(name: str) -> torch.device:
    """The torch device for ``auto``, ``cpu`` or ``cuda``.

    Raises:
        ConfigError: cuda asked for but not available.
    """
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda, but torch sees no CUDA device")
    return torch.device(name)


class Trainer:
    """Owns the envs, the learner, the replay and the run directory of one training run.

    Args:
        config: the run.
    """

    def __init__(self, config: TrainConfig):
        self.config = config
        self.out = Path(config.out)
        self.checkpoints = self.out / "checkpoints"
        self.device = resolve_device(config.device)
        options = parse_options(config.env_options)
        self.envs = EnvBatch(config.env, config.piece, options, config.seed, config.num_envs)
        self.eval_env = make_env(config.env, config.piece, options, config.seed)
        layout, action_dim = self.envs.layout, self.envs.action_dim
        self.agent = DroQ(
            layout, action_dim, config.network, config.droq, config.seed, self.device
        )
        self.replay = ReplayBuffer(layout, action_dim, config.replay_capacity, config.num_envs)
        self.demonstrations = self._load_demonstrations() if config.demonstrations else None
        self.rng = np.random.default_rng(config.seed)  # warm-up actions, replay sampling
        self.explore = torch.Generator(self.device).manual_seed(config.seed + 2)
        self.step = 0
        n = config.num_envs
        self.obs = np.zeros((n, layout.size), np.float32)
        self.episode_index = [0] * n
        self.episode_return = [0.0] * n
        self.episode_actions: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.finished_returns: list[float] = []
        self.log_means, self.row_means = _Means(), _Means()

    def start(self) -> None:
        """Begins a fresh run: writes config.json, clones the demonstrations, resets every env."""
        self._write_config()
        if self.demonstrations is not None:
            self.pretrain()
        self._rebuild_episodes()

    def pretrain(self) -> dict[str, float]:
        """``config.bc_updates`` behaviour-cloning updates on the demonstrations.

        Returns:
            The mean critic_loss, q and bc_loss of the updates (empty without updates).
        """
        means = _Means()
        for _ in range(self.config.bc_updates):
            batch = self.demonstrations.sample(self.config.droq.batch_size, self.rng)
            means.add(self.agent.pretrain(self.agent.batch(vars(batch))))
        return means.pop()

    def sample(self) -> tuple[Transitions, int]:
        """A DroQ batch, ``demo_ratio`` of it (its first rows, counted by the int returned with
        it) from the demonstrations when there are some."""
        size, ratio = self.config.droq.batch_size, self.config.demo_ratio
        return sample_mixed(self.replay, self.demonstrations, size, ratio, self.rng)

    def sample_utd(self) -> tuple[list[Batch], int]:
        """The ``utd_ratio`` batches of one DroQ update, and the demonstrated rows of each."""
        samples = [self.sample() for _ in range(self.config.droq.utd_ratio)]
        return [self.agent.batch(vars(batch)) for batch, _ in samples], samples[-1][1]

    def resume(self, payload: dict) -> None:
        """Restores a training checkpoint and rebuilds the episodes in progress."""
        path = self.checkpoints / "last.pt"
        state = payload["training"]
        checkpoint.load_weights(self.agent.actor, payload["actor"], path, "actor")
        try:
            self.agent.load_state_dict(state["agent"])
        except (KeyError, RuntimeError, ValueError) as error:
            raise CheckpointError(f"{path}: the learner state does not fit: {error}") from None
        try:
            self.replay.load(self.checkpoints / state["replay"])
        except ReplayError as error:
            raise CheckpointError(f"{path}: {error}") from None
        self.rng.bit_generator.state = state["rng"]
        self.explore.set_state(state["explore"])
        self.step = state["step"]
        episodes = state["episodes"]
        self.obs[...] = episodes["obs"].numpy()
        self.episode_index = list(episodes["index"])
        self.episode_return = list(episodes["return"])
        self.episode_actions = [list(a.numpy()) for a in episodes["actions"]]
        self.finished_returns = list(state["finished_returns"])
        self.log_means.restore(state["log_means"], self.device)
        self.row_means.restore(state["row_means"], self.device)
        self._truncate_metrics()
        self._write_config()
        self._rebuild_episodes(expected=self.obs.copy())

    def run(self, writer: SummaryWriter) -> None:
        """Trains until ``config.steps``, evaluating, logging and checkpointing on schedule."""
        config = self.config
        progress = tqdm(
            total=config.steps, initial=self.step, unit="step", disable=None, dynamic_ncols=True
        )
        clock, clock_step = time.perf_counter(), self.step
        while self.step < config.steps:
            before = self.step
            self._env_step()
            if self.step >= config.warmup and len(self.replay):
                for _ in range(config.num_envs):
                    info = self.agent.update(*self.sample_utd())
                    self.log_means.add(info)
                    self.row_means.add(info)
            progress.update(self.step - before)
            if _crossed(before, self.step, config.log_interval):
                for name, value in self.log_means.pop().items():
                    writer.add_scalar(f"train/{name}", value, self.step)
            if _crossed(before, self.step, config.eval_interval) or self.step >= config.steps:
                rate = (self.step - clock_step) / (time.perf_counter() - clock)
                row = self._evaluate_and_record(writer, rate)
                clock, clock_step = time.perf_counter(), self.step
                progress.set_postfix(
                    eval_return=f"{row['eval_episode_return']:.1f}", key_f1=f"{row['key_f1']:.3f}"
                )
            if _crossed(before, self.step, config.checkpoint_interval) or (
                self.step >= config.steps
            ):
                self.save()
        progress.close()

    def save(self) -> None:
        """Writes the replay file, then ``last.pt`` naming it, then drops older replay files."""
        replay_name = f"replay-{self.step:012d}.npz"
        self.replay.save(self.checkpoints / replay_name)
        training = {
            "config": to_dict(self.config),
            "step": self.step,
            "agent": self.agent.state_dict(),
            "rng": self.rng.bit_generator.state,
            "explore": self.explore.get_state(),
            "replay": replay_name,
            "episodes": {
                "obs": torch.from_numpy(self.obs.copy()),
                "index": list(self.episode_index),
                "return": list(self.episode_return),
                "actions": [
                    torch.from_numpy(np.array(a, np.float32).reshape(-1, self.envs.action_dim))
                    for a in self.episode_actions
                ],
            },
            "finished_returns": list(self.finished_returns),
            "log_means": self.log_means.state(),
            "row_means": self.row_means.state(),
        }
        checkpoint.save(
            self.checkpoints / "last.pt", {**self.agent.policy.payload(), "training": training}
        )
        for old in self.checkpoints.glob("replay-*.npz"):
            if old.name != replay_name:
                old.unlink()

    def close(self) -> None:
        """Closes the environments."""
        self.envs.close()
        self.eval_env.close()

    def _load_demonstrations(self) -> ReplayBuffer:
        physics = self.eval_env.unwrapped.physics
        try:
            replay, loaded = load_demonstrations(
                self.config.demonstrations,
                self.envs.layout,
                physics.joint_names,
                physics.ctrl_range,
                self.config.replay_capacity,
            )
        except ValueError as error:  # the assembler's: an observation it cannot rebuild
            raise ConfigError(f"cannot learn from demonstrations: {error}") from None
        for bag, _, damage in loaded:
            if damage:
                warnings.warn(f"{bag}: {damage}; learning from the readable part", stacklevel=2)
        return replay

    def _write_config(self) -> None:
        text = json.dumps(to_dict(self.config), indent=2)
        checkpoint.atomic_write(self.out / "config.json", lambda f: f.write(text.encode()))

    def _env_step(self) -> None:
        config, n = self.config, self.config.num_envs
        if self.step < config.warmup:
            actions = self.rng.uniform(-1.0, 1.0, (n, self.envs.action_dim)).astype(np.float32)
        else:
            actions = self.agent.policy.act(self.obs, deterministic=False, generator=self.explore)
        next_obs, rewards, terminated, truncated = self.envs.step(actions)
        seeds = {}
        for i in range(n):
            self.replay.add(i, self.obs[i], actions[i], rewards[i], 0.0 if terminated[i] else 1.0)
            self.episode_return[i] += float(rewards[i])
            self.episode_actions[i].append(actions[i])
            if terminated[i] or truncated[i]:
                self.replay.close(i, next_obs[i])
                self.finished_returns.append(self.episode_return[i])
                self.episode_index[i] += 1
                self.episode_return[i] = 0.0
                self.episode_actions[i] = []
                seeds[i] = self._seed(i)
        if seeds:
            self.envs.reset(seeds, next_obs)
        self.obs = next_obs.astype(np.float32, copy=False)
        self.step += n

    def _seed(self, i: int) -> int:
        return episode_seed(self.config.seed, TRAIN, i, self.episode_index[i])

    def _rebuild_episodes(self, expected: np.ndarray | None = None) -> None:
        plans = {
            i: (self._seed(i), np.array(a, np.float32).reshape(-1, self.envs.action_dim))
            for i, a in enumerate(self.episode_actions)
        }
        for i, obs in self.envs.replay(plans).items():
            if expected is not None and not np.array_equal(obs, expected[i]):
                warnings.warn(
                    f"env {i} did not replay its episode exactly; starting a new one", stacklevel=2
                )
                self.replay.abandon(i)
                self.episode_index[i] += 1
                self.episode_return[i] = 0.0
                self.episode_actions[i] = []
                obs = self.envs.replay({i: (self._seed(i), np.zeros((0, 1)))})[i]
            self.obs[i] = obs

    def _evaluate(self) -> dict[str, float]:
        """Deterministic episodes on the eval env: return, key and pedal P/R/F1 (means)."""
        policy, layout = self.agent.policy, self.envs.layout
        scores = []
        for episode in range(self.config.eval_episodes):
            seed = episode_seed(self.config.seed, EVAL, self.step, episode)
            obs, _ = self.eval_env.reset(seed=seed)
            total, truth, pressed, done = 0.0, [], [], False
            while not done:
                obs_next, reward, terminated, truncated, info = self.eval_env.step(policy.act(obs))
                total += reward
                if layout.has_goal and "key_activation" in info:
                    truth.append(obs[layout.slices[GOAL]][: layout.frame_size] > 0.5)
                    pressed.append(np.append(info["key_activation"], info["sustain_activation"]))
                obs, done = obs_next, terminated or truncated
            score = {"eval_episode_return": total}
            if truth:
                truth, pressed = np.array(truth, bool), np.array(pressed, bool)
                for prefix, columns in (
                    ("key", slice(0, NUM_KEYS)),
                    ("sustain", slice(NUM_KEYS, None)),
                ):
                    # a piece that never asks for the pedal has no pedal score (NaN), not 1.0
                    p, r, f1 = (
                        precision_recall_f1(truth[:, columns], pressed[:, columns])
                        if is_applicable(truth[:, columns])
                        else (math.nan,) * 3
                    )
                    score.update(
                        {f"{prefix}_precision": p, f"{prefix}_recall": r, f"{prefix}_f1": f1}
                    )
            scores.append(score)
        return {name: float(np.mean([s[name] for s in scores])) for name in scores[0]}

    def _evaluate_and_record(self, writer: SummaryWriter, steps_per_second: float) -> dict:
        row = dict.fromkeys(METRICS, math.nan)
        row.update(self.row_means.pop())
        row.update(self._evaluate())
        row["step"] = self.step
        row["steps_per_second"] = steps_per_second
        if self.finished_returns:
            row["train_episode_return"] = float(np.mean(self.finished_returns))
        self.finished_returns = []
        for name in METRICS[1:]:
            if not math.isnan(row[name]):
                group = "eval" if name.startswith(("eval", "key", "sustain")) else "train"
                writer.add_scalar(f"{group}/{name}", row[name], self.step)
        writer.flush()
        path = self.out / "metrics.csv"
        new = not path.exists()
        with path.open("a", newline="") as file:
            out = csv.DictWriter(file, METRICS)
            if new:
                out.writeheader()
            out.writerow({k: row[k] for k in METRICS})
        return row

    def _truncate_metrics(self) -> None:
        """Drops the rows written after the checkpoint (a killed run may have logged some)."""
        path = self.out / "metrics.csv"
        if not path.exists():
            return
        with path.open(newline="") as file:
            rows = [r for r in csv.DictReader(file) if int(float(r["step"])) <= self.step]
        text = io.StringIO()
        out = csv.DictWriter(text, METRICS)
        out.writeheader()
        out.writerows(rows)
        checkpoint.atomic_write(path, lambda f: f.write(text.getvalue().encode()))


def _crossed(before: int, after: int, interval: int) -> bool:
    return after // interval > before // interval


def parse_config(argv=None) -> tuple[TrainConfig, dict | None]:
    """The TrainConfig of a command line, and the checkpoint to resume (None if fresh).

    One flag per field, nested configs' included (see ``--help``). With ``--resume`` and an
    existing checkpoint, the run's saved config is the base and only the fields in
    RESUME_MAY_CHANGE may differ from it. A flag value that a config rejects exits like any
    other bad flag (status 2, tyro's message).

    Raises:
        ConfigError: a run in ``--out`` without ``--resume``, or a resume that changes the run.
        CheckpointError: the checkpoint to resume cannot be read.
    """
    config = _parse_flags(argv, TrainConfig())
    last = Path(config.out) / "checkpoints" / "last.pt"
    if not last.exists():
        return config, None
    if not config.resume:
        raise ConfigError(f"{config.out} already holds a run; pass --resume or another --out")
    payload = checkpoint.load(last)
    try:
        saved = from_dict(TrainConfig, payload["training"]["config"])
    except (KeyError, TypeError) as error:
        raise CheckpointError(f"{last} is not a training checkpoint ({error})") from None
    except ConfigError as error:  # e.g. updates_per_step, before utd_ratio and stacked critics
        raise CheckpointError(
            f"{last} was saved by another version of train and cannot be resumed ({error}); "
            "start a new run in another --out (its actor still loads as a policy)"
        ) from None
    merged = _parse_flags(argv, saved)
    saved_fields, merged_fields = _flat(to_dict(saved)), _flat(to_dict(merged))
    changed = [
        name
        for name, value in merged_fields.items()
        if name not in RESUME_MAY_CHANGE and value != saved_fields[name]
    ]
    if changed:
        raise ConfigError(f"--resume cannot change {', '.join(changed)} of the saved run")
    return merged, payload


def _parse_flags(argv, defaults: TrainConfig) -> TrainConfig:
    # OmitArgPrefixes: --batch-size rather than --droq.batch-size (field names are unique)
    return tyro.cli(
        TrainConfig,
        args=argv,
        default=defaults,
        prog="train",
        description="Train a DroQ policy (RoboPianist / RNN-MLP) in-process.",
        config=(tyro.conf.OmitArgPrefixes,),
    )


def _flat(values: dict) -> dict:
    """The fields of a nested config dict, at any depth, by name."""
    flat = {}
    for name, value in values.items():
        flat.update(_flat(value) if isinstance(value, dict) else {name: value})
    return flat


def main(argv=None) -> int:
    """Entry point of ``train``: parses flags, trains, returns the exit status."""
    trainer = None
    try:
        config, payload = parse_config(argv)
        if config.threads:
            torch.set_num_threads(config.threads)
        trainer = Trainer(config)
        if payload is None:
            trainer.start()
        else:
            trainer.resume(payload)
        with SummaryWriter(str(trainer.out / "tensorboard"), purge_step=trainer.step or None) as w:
            trainer.run(w)
    except (
        BagError,
        ConfigError,
        CheckpointError,
        EnvSpecError,
        LayoutError,
        ReplayError,
    ) as error:
        print(f"train: error: {error}", file=sys.stderr)
        return 2
    finally:
        if trainer is not None:
            trainer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""In-process DroQ training: ``python -m piano_policy.train --piece twinkle --encoder rnn``.

The envs feed a :class:`piano_policy.learner.Learner` (a replay stream per env), which updates
in line. The run directory gets ``config.json``, ``metrics.csv`` (one row per evaluation),
``tensorboard/``, ``checkpoints/update_N.pt`` (the policy after N updates) and
``checkpoints/last.pt`` (with its replay file ``replay-<N>.npz``, the optimisers and every RNG
state). ``--resume`` continues from ``last.pt`` and says from which step: the episodes that were
in progress are rebuilt by replaying their actions from their reset seeds, so a resumed run makes
the same updates as an uninterrupted one (for deterministic environments).

Updates start once the replay holds ``--warmup`` transitions; the first ``--random-steps``
steps (by default as many as ``--warmup``) act uniformly at random.

``--demonstrations BAG ...`` (the expert's performances of the piece, recorded by the graph)
go to a replay of their own: a fresh run first makes ``--bc-updates`` behaviour-cloning updates
on them, then every DroQ batch takes ``--demo-ratio`` of its transitions from them (RLPD);
``--bc-weight`` (with a low ``--initial-temperature``) keeps the actor near them through RL.
"""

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

from piano_eval.bag import BagError
from piano_eval.episodes import SCORE_NAMES
from piano_eval.metrics import is_applicable, precision_recall_f1
from piano_policy import checkpoint
from piano_policy.checkpoint import CheckpointError
from piano_policy.config import ConfigError, from_dict, to_dict
from piano_policy.droq import DroQConfig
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
from piano_policy.learner import Learner, LearnerConfig, portable_generator_state
from piano_policy.networks import NetworkConfig
from piano_policy.policy import Policy
from piano_policy.replay import ReplayBuffer, ReplayError, Transitions
from piano_policy.residual import Residual, search_offsets, zero_correction

NUM_KEYS = 88
METRICS = (
    "step",
    "train_episode_return",
    "eval_episode_return",
    *SCORE_NAMES,
    "critic_loss",
    "actor_loss",
    "temperature",
    "entropy",
    "q",
    "steps_per_second",
)
# What a bad configuration, checkpoint, bag or env raises (a one-line message, exit status 2).
TRAIN_ERRORS = (BagError, ConfigError, CheckpointError, EnvSpecError, LayoutError, ReplayError)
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
        "compile",
    }
)


@dataclass(frozen=True)
class TrainConfig(LearnerConfig):
    """A training run: the learner's options, the environment, the budget, the schedule."""

    out: str = "runs/train"
    """run directory (checkpoints/, metrics.csv, tensorboard/, config.json)"""
    warmup: int = 5000
    """transitions in the replay before the first update"""
    checkpoint_interval: int = 50_000
    """updates between checkpoints update_N.pt (and a resumable last.pt); one is also written
    at the end"""
    env: str = PIANO
    """environment: piano, or gymnasium:ID (e.g. gymnasium:Pendulum-v1)"""
    piece: str = "twinkle"
    """piece of the piano env"""
    env_options: tuple[str, ...] = ()
    """KEY=VALUE options of the env factory (e.g. n_steps_lookahead=10)"""
    steps: int = 1_000_000
    """environment steps to train for (over all envs)"""
    random_steps: int | None = None
    """steps of uniform random actions before the policy acts (None: as many as warmup)"""
    num_envs: int = 1
    """environments stepped together (worker processes when more than 1)"""
    eval_interval: int = 10_000
    """steps between evaluations (deterministic policy, key and pedal P/R/F1)"""
    eval_episodes: int = 1
    """episodes per evaluation"""
    log_interval: int = 1000
    """steps between training scalars in TensorBoard"""
    resume: bool = False
    """continue the run in --out from its last checkpoint"""
    threads: int = 0
    """CPU threads of torch (0: torch's default); 1 is fastest on a shared or small CPU"""
    initial_actor: str = ""
    """an actor checkpoint (.pt) a fresh run starts from instead of random weights (refining a
    distilled student); its observation layout, architecture and action size must be the
    run's"""
    residual_scale: float = 0.0
    """> 0: a residual player: the network's action corrects the piano expert's command by up
    to this many canonical units, from a zero mean head (it starts at the expert's F1); 0: the
    network's action is the command"""
    residual_teacher: Literal["plan", "search"] = "plan"
    """the expert a residual player corrects: its plan, or the plan with the forearm offsets its
    search finds in one episode (kept in the checkpoints)"""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """architecture"""
    droq: DroQConfig = field(default_factory=DroQConfig)
    """learner hyperparameters"""

    def __post_init__(self):
        super().__post_init__()
        for name in ("steps", "num_envs", "eval_interval", "eval_episodes", "log_interval"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.threads < 0:
            raise ConfigError(f"threads must be >= 0, got {self.threads}")
        if self.random_steps is not None and self.random_steps < 0:
            raise ConfigError(f"random_steps must be >= 0, got {self.random_steps}")
        if self.demonstrations and self.env != PIANO:
            raise ConfigError(f"demonstrations are bags of the piano graph, not of {self.env}")
        if self.residual_scale and self.env != PIANO:
            raise ConfigError(f"a residual player corrects the piano expert, not {self.env}")
        if self.residual_teacher not in ("plan", "search"):
            raise ConfigError(f"unknown residual_teacher {self.residual_teacher!r}")


class Trainer:
    """Steps the envs of one training run and feeds them to its :class:`Learner` (one replay
    stream per env), which updates in line, evaluating and checkpointing on schedule.

    Args:
        config: the run.
    """

    def __init__(self, config: TrainConfig):
        self.config = config
        self.out = Path(config.out)
        options = parse_options(config.env_options)
        residual = self._residual(options)
        self.envs = EnvBatch(
            config.env, config.piece, options, config.seed, config.num_envs, residual
        )
        self.eval_env = make_env(config.env, config.piece, options, config.seed, 0, residual)
        layout, action_dim = self.envs.layout, self.envs.action_dim
        self.learner = Learner(
            config, layout, action_dim, config.network, config.droq, config.num_envs
        )
        if residual is not None:  # a resume loads the learned weights over the zeros
            self.learner.agent.policy.residual = residual
            zero_correction(self.learner.agent.actor)
        self.learner.training_state = self._state
        self.device = self.learner.device
        if config.demonstrations:
            self._load_demonstrations()
        self.action_rng = np.random.default_rng(config.seed + 3)  # the random steps' actions
        self.explore = torch.Generator(self.device).manual_seed(config.seed + 2)
        self.step = 0
        n = config.num_envs
        self.obs = np.zeros((n, layout.size), np.float32)
        self.episode_index = [0] * n
        self.episode_return = [0.0] * n
        self.episode_actions: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.finished_returns: list[float] = []

    def _residual(self, options: dict) -> Residual | None:
        """What a residual player corrects (None for a plain one); the search teacher's
        offsets come from one clean episode, seed 0, as deterministic as the env."""
        config = self.config
        if not config.residual_scale:
            return None
        offsets = None
        if config.residual_teacher == "search":
            env = make_env(config.env, config.piece, options, config.seed)
            offsets = search_offsets(env.unwrapped)
            env.close()
        return Residual(config.residual_scale, offsets)

    @property
    def replay(self) -> ReplayBuffer:
        """The learner's replay (a stream per env)."""
        return self.learner.replay

    @property
    def demonstrations(self) -> ReplayBuffer | None:
        """The demonstrations' replay, None without them."""
        return self.learner.demonstrations

    def sample(self) -> tuple[Transitions, int]:
        """A DroQ batch, as :meth:`Learner.sample` draws it."""
        return self.learner.sample()

    def start(self) -> None:
        """Begins a fresh run: writes config.json, clones the demonstrations, resets every env."""
        self._write_config()
        if self.config.initial_actor:
            self._load_initial_actor()
        self.learner.pretrain()
        self._rebuild_episodes()

    def _load_initial_actor(self) -> None:
        """The weights of ``initial_actor`` into the agent's actor (its optimizer starts fresh).

        Raises:
            CheckpointError: unreadable, or another layout, architecture or action size, or a
                residual actor for a plain run (or the reverse).
        """
        path, ours = self.config.initial_actor, self.learner.agent.policy
        theirs = Policy.from_checkpoint(
            path, ours.layout, self.config.network, self.device, self.envs.action_dim
        )
        if (theirs.residual is None) != (ours.residual is None):
            kinds = {True: "a plain", False: "a residual"}
            raise CheckpointError(
                f"{path} is {kinds[theirs.residual is None]} actor, but this run trains "
                f"{kinds[ours.residual is None]} one"
            )
        ours.actor.load_state_dict(theirs.actor.state_dict())

    def resume(self, payload: dict) -> None:
        """Restores a training checkpoint and rebuilds the episodes in progress."""
        state = payload["training"]
        self.learner.restore(payload)
        self.action_rng.bit_generator.state = state["action_rng"]
        self.explore.set_state(portable_generator_state(self.explore, state["explore"], "explore"))
        self.step = state["step"]
        episodes = state["episodes"]
        self.obs[...] = episodes["obs"].numpy()
        self.episode_index = list(episodes["index"])
        self.episode_return = list(episodes["return"])
        self.episode_actions = [list(a.numpy()) for a in episodes["actions"]]
        self.finished_returns = list(state["finished_returns"])
        self.learner.truncate_metrics(METRICS, self.step)
        self._write_config()
        self._rebuild_episodes(expected=self.obs.copy())
        print(f"train: resumed from step {self.step} ({self.learner.updates} updates)")

    def run(self, writer: SummaryWriter) -> None:
        """Trains until ``config.steps``, evaluating, logging and checkpointing on schedule."""
        config, learner = self.config, self.learner
        progress = learner.progress(config.steps, self.step, "step")
        clock, clock_step = time.perf_counter(), self.step
        while self.step < config.steps:
            before = self.step
            self._env_step()
            checkpoint_due = learner.ready() and learner.learn(config.num_envs)
            progress.update(self.step - before)
            if _crossed(before, self.step, config.log_interval):
                learner.write_scalars(writer, self.step)
            if _crossed(before, self.step, config.eval_interval) or self.step >= config.steps:
                rate = (self.step - clock_step) / (time.perf_counter() - clock)
                row = self._evaluate_and_record(writer, rate)
                clock, clock_step = time.perf_counter(), self.step
                progress.set_postfix(
                    eval_return=f"{row['eval_episode_return']:.1f}", key_f1=f"{row['key_f1']:.3f}"
                )
                # a line per evaluation, for a log where no bar shows
                f1 = "" if math.isnan(row["key_f1"]) else f", key F1 {row['key_f1']:.3f}"
                progress.write(
                    f"train: step {self.step}/{config.steps}, {learner.updates} updates: eval "
                    f"return {row['eval_episode_return']:.2f}{f1}, {rate:.1f} steps/s",
                    file=sys.stdout,
                )
            if checkpoint_due or self.step >= config.steps:
                learner.save_checkpoint()
        progress.close()

    def close(self) -> None:
        """Closes the environments."""
        self.envs.close()
        self.eval_env.close()

    def _state(self) -> dict:
        """The run's part of last.pt beside the learner's: the envs' episodes and the clocks."""
        return {
            "config": to_dict(self.config),
            "step": self.step,
            "action_rng": self.action_rng.bit_generator.state,
            "explore": self.explore.get_state(),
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
        }

    def _load_demonstrations(self) -> None:
        physics = self.eval_env.unwrapped.physics
        try:
            loaded = self.learner.load_demonstrations(physics.joint_names, physics.ctrl_range)
        except ValueError as error:  # the assembler's: an observation it cannot rebuild
            raise ConfigError(f"cannot learn from demonstrations: {error}") from None
        for bag, _, damage in loaded:
            if damage:
                warnings.warn(f"{bag}: {damage}; learning from the readable part", stacklevel=2)

    def _write_config(self) -> None:
        text = json.dumps(to_dict(self.config), indent=2)
        checkpoint.atomic_write(self.out / "config.json", lambda f: f.write(text.encode()))

    def _env_step(self) -> None:
        config, n = self.config, self.config.num_envs
        random_steps = config.warmup if config.random_steps is None else config.random_steps
        if self.step < random_steps:
            shape = (n, self.envs.action_dim)
            actions = self.action_rng.uniform(-1.0, 1.0, shape).astype(np.float32)
        else:
            actions = self.learner.agent.policy.act(
                self.obs, deterministic=False, generator=self.explore
            )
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
        policy, layout = self.learner.agent.policy, self.envs.layout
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
        row.update(self.learner.row_means.pop())
        row.update(self._evaluate())
        row["step"] = self.step
        row["steps_per_second"] = steps_per_second
        if self.finished_returns:
            row["train_episode_return"] = float(np.mean(self.finished_returns))
        self.finished_returns = []
        self.learner.write_row(writer, METRICS, row)
        return row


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
    payload, saved = _load_last(last)
    merged = _parse_flags(argv, saved)
    _check_same_run(saved, merged)
    return merged, payload


def resume_payload(config: TrainConfig) -> dict | None:
    """The checkpoint from which the run of ``config`` goes on (its ``last.pt``), or None when
    ``config.out`` holds none.

    Raises:
        ConfigError: ``config`` changes a field of the saved run outside RESUME_MAY_CHANGE.
        CheckpointError: the checkpoint cannot be read.
    """
    last = Path(config.out) / "checkpoints" / "last.pt"
    if not last.exists():
        return None
    payload, saved = _load_last(last)
    _check_same_run(saved, config)
    return payload


def _load_last(last: Path) -> tuple[dict, TrainConfig]:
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
    return payload, saved


def _check_same_run(saved: TrainConfig, config: TrainConfig) -> None:
    saved_fields, fields = _flat(to_dict(saved)), _flat(to_dict(config))
    changed = [
        name
        for name, value in fields.items()
        if name not in RESUME_MAY_CHANGE and value != saved_fields[name]
    ]
    if changed:
        raise ConfigError(f"--resume cannot change {', '.join(changed)} of the saved run")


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


def train(config: TrainConfig, payload: dict | None = None) -> None:
    """Trains the run of ``config``: afresh, or on from ``payload`` (its loaded last.pt)."""
    if config.threads:
        torch.set_num_threads(config.threads)
    trainer = Trainer(config)
    try:
        if payload is None:
            trainer.start()
        else:
            trainer.resume(payload)
        with SummaryWriter(str(trainer.out / "tensorboard"), purge_step=trainer.step or None) as w:
            trainer.run(w)
    finally:
        trainer.close()


def main(argv=None) -> int:
    """Entry point of ``train``: parses flags, trains, returns the exit status."""
    try:
        train(*parse_config(argv))
    except TRAIN_ERRORS as error:
        print(f"train: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

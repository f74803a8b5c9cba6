"""The learner: DroQ from the replay streams of its sources, free of ROS.

A :class:`Learner` owns the agent, one replay stream per source of transitions (an env of
``train``, a recorded bag, a live graph), the demonstrations' replay and its mixing, the
behaviour-cloning pretraining, the update schedule (each update: ``utd_ratio`` critic steps and
one actor and temperature step), the checkpoints (``update_N.pt`` and ``last.pt``), resuming,
and the metrics (``metrics.csv`` and TensorBoard). ``train`` steps its envs and calls it in
line; ``learner_node`` feeds it from executor callbacks and runs its updates in a
:class:`LearnerWorker` thread, so no message waits on an update.
"""

import csv
import hashlib
import io
import math
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from piano_graph.topics import DEFAULT_NAMESPACE
from piano_policy import checkpoint
from piano_policy.checkpoint import CheckpointError
from piano_policy.config import ConfigError
from piano_policy.droq import Batch, DroQ, DroQConfig
from piano_policy.layout import ObservationLayout
from piano_policy.networks import NetworkConfig
from piano_policy.replay import ReplayBuffer, ReplayError, Transitions, sample_mixed
from piano_policy.transitions import TransitionAssembler, load_bag, load_demonstrations

DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class LearnerConfig:
    """The learner's options, shared by ``train`` (flags) and ``learner_node`` (parameters)."""

    out: str = "runs/learner"
    """run directory (checkpoints/, metrics.csv, tensorboard/)"""
    seed: int = 42
    """seed of the weights, the updates and the replay sampling (and of train's envs)"""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """torch device; auto picks cuda when available"""
    replay_capacity: int = 1_000_000
    """transitions the replay holds (split evenly over its sources)"""
    warmup: int = 256
    """transitions in the replay before the first update"""
    checkpoint_interval: int = 1000
    """updates between checkpoints update_N.pt (and last.pt); one is also written at the end"""
    demonstrations: tuple[str, ...] = ()
    """bags of the graph performing the piece (e.g. the expert's), in a replay of their own"""
    bc_updates: int = 2000
    """behaviour-cloning updates on the demonstrations before RL (with demonstrations)"""
    demo_ratio: float = 0.5
    """share of each DroQ batch drawn from the demonstrations (with demonstrations)"""

    def __post_init__(self):
        for name in ("replay_capacity", "checkpoint_interval"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("warmup", "bc_updates"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.demo_ratio <= 1.0:
            raise ConfigError(f"demo_ratio must be in [0, 1], got {self.demo_ratio}")
        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {', '.join(DEVICES)}, got {self.device!r}")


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


def portable_generator_state(generator: torch.Generator, saved: torch.Tensor, what: str):
    """A state for ``generator`` from ``saved``, which may come from another device's generator.

    A CPU generator's state (Mersenne Twister, 5056 bytes) and a CUDA one's (Philox seed and
    offset, 16 bytes) do not fit each other: a state of the other kind reseeds ``generator``
    from a digest of it (same saved state, same draws), with a warning that the draws now
    differ from an uninterrupted run's.
    """
    saved = torch.as_tensor(saved, dtype=torch.uint8).cpu()
    if saved.numel() == generator.get_state().numel():
        return saved
    seed = int.from_bytes(hashlib.sha256(saved.numpy().tobytes()).digest()[:8], "little")
    generator.manual_seed(seed >> 1)  # a non-negative int64
    warnings.warn(
        f"the {what} generator state was saved on another kind of device; {generator.device} "
        "continues from a seed derived from it (its draws differ from an uninterrupted run's)",
        stacklevel=2,
    )
    return generator.get_state()


class Means:
    """Running means of scalars, kept as device tensors so logging never waits on the GPU."""

    def __init__(self):
        self.sums: dict[str, torch.Tensor] = {}
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()  # the node's updates add, its reports pop

    def add(self, values: dict[str, torch.Tensor]) -> None:
        with self._lock:
            for name, value in values.items():
                self.sums[name] = self.sums.get(name, 0.0) + value
                self.counts[name] = self.counts.get(name, 0) + 1

    def pop(self) -> dict[str, float]:
        with self._lock:
            sums, counts = self.sums, self.counts
            self.sums, self.counts = {}, {}
        return {name: float(sums[name]) / counts[name] for name in sums}

    def state(self) -> dict:
        return {
            "sums": {k: torch.as_tensor(v).cpu() for k, v in self.sums.items()},
            "counts": dict(self.counts),
        }

    def restore(self, state: dict, device: torch.device) -> None:
        self.sums = {k: v.to(device) for k, v in state["sums"].items()}
        self.counts = dict(state["counts"])


class _LockedStream:
    """The replay as an assembler writes it, under the learner's lock (a sampling thread
    reads it meanwhile)."""

    def __init__(self, replay: ReplayBuffer, lock: threading.Lock):
        self.layout = replay.layout
        self._replay, self._lock = replay, lock

    def add(self, *args) -> None:
        with self._lock:
            self._replay.add(*args)

    def close(self, *args) -> None:
        with self._lock:
            self._replay.close(*args)

    def abandon(self, *args) -> None:
        with self._lock:
            self._replay.abandon(*args)


@dataclass
class Source:
    """One feed of transitions: a recorded bag or a live graph, with an assembler of its own
    writing a replay stream of its own (episodes are keyed by (source, episode, step))."""

    name: str
    kind: Literal["bag", "graph"]
    assembler: TransitionAssembler

    def counts(self) -> str:
        """Its counters as one log phrase."""
        a = self.assembler
        missing = ", ".join(f"{part} {count}" for part, count in sorted(a.missing.items()))
        return (
            f"{self.name}: published {a.published}, received {a.received}, "
            f"stored {a.transitions}, dropped {a.dropped}"
            + (f" (cut where missing: {missing})" if missing else "")
        )


class Learner:
    """DroQ and its replay, fed by ``num_streams`` sources.

    Args:
        config: the learner's options.
        layout: the observation layout.
        action_dim: |A|.
        network: the architecture.
        droq: DroQ's hyperparameters.
        num_streams: sources feeding the replay (each a stream of its own).
    """

    def __init__(
        self,
        config: LearnerConfig,
        layout: ObservationLayout,
        action_dim: int,
        network: NetworkConfig,
        droq: DroQConfig,
        num_streams: int = 1,
    ):
        self.config = config
        self.device = resolve_device(config.device)
        self.agent = DroQ(layout, action_dim, network, droq, config.seed, self.device)
        self.replay = ReplayBuffer(layout, action_dim, config.replay_capacity, num_streams)
        self.demonstrations: ReplayBuffer | None = None
        self.sources: list[Source] = []
        self.rng = np.random.default_rng(config.seed)  # replay sampling
        self.lock = threading.Lock()  # the replay: sources write it, updates sample it
        self.bc_updates = 0
        self.log_means, self.row_means = Means(), Means()
        self.checkpoints = Path(config.out) / "checkpoints"
        self.on_checkpoint: Callable[[Path], None] | None = None
        """Called with each update_N.pt written (the node announces it)."""
        self.training_state: Callable[[], dict] | None = None
        """The driver's part of a resumable last.pt (train's envs); None: last.pt is the
        policy alone."""

    # ------------------------------------------------------------------ sources

    def add_source(self, name: str, kind: str, joint_names, ctrl_range) -> Source:
        """A source writing the next replay stream.

        Raises:
            ReplayError: every stream has its source already.
        """
        stream = len(self.sources)
        if stream >= self.replay.num_streams:
            raise ReplayError(f"the replay has {self.replay.num_streams} streams, all taken")
        locked = _LockedStream(self.replay, self.lock)
        source = Source(name, kind, TransitionAssembler(locked, joint_names, ctrl_range, stream))
        self.sources.append(source)
        return source

    def load_bag(self, source: Source, namespace: str = DEFAULT_NAMESPACE):
        """Feeds the bag ``source.name`` to its stream; returns (transitions, damage) as
        :func:`piano_policy.transitions.load_bag`."""
        return load_bag(source.name, source.assembler, namespace)

    def load_demonstrations(self, joint_names, ctrl_range, namespace: str = DEFAULT_NAMESPACE):
        """Loads ``config.demonstrations`` into a replay of their own (a stream per bag);
        returns (bag, transitions, damage) of each."""
        self.demonstrations, loaded = load_demonstrations(
            self.config.demonstrations,
            self.replay.layout,
            joint_names,
            ctrl_range,
            self.config.replay_capacity,
            namespace,
        )
        return loaded

    @property
    def stored(self) -> int:
        """Transitions its sources have stored since the start: the inserts that the rate
        limiter counts (the replay keeps the latest ``replay_capacity`` of them)."""
        return sum(source.assembler.transitions for source in self.sources)

    def describe_sources(self) -> str:
        """How many transitions the replay holds and from what, e.g. "161 from 1 bag(s)"."""
        kinds = [f"{sum(s.kind == k for s in self.sources)} {k}(s)" for k in ("bag", "graph")]
        present = [text for text in kinds if not text.startswith("0 ")]
        return f"{len(self.replay)} from {' and '.join(present) or 'no source'}"

    # ------------------------------------------------------------------ updates

    @property
    def pretrained(self) -> bool:
        """Whether the behaviour cloning is done (or there is none to do)."""
        return self.demonstrations is None or self.bc_updates >= self.config.bc_updates

    def ready(self) -> bool:
        """Whether the replay holds the warm-up's transitions (and at least one)."""
        return len(self.replay) >= max(self.config.warmup, 1)

    def sample(self) -> tuple[Transitions, int]:
        """A DroQ batch, ``demo_ratio`` of it (its first rows, counted by the int returned with
        it) from the demonstrations when there are some."""
        size, ratio = self.agent.config.batch_size, self.config.demo_ratio
        with self.lock:
            return sample_mixed(self.replay, self.demonstrations, size, ratio, self.rng)

    def sample_utd(self) -> tuple[list[Batch], int]:
        """The ``utd_ratio`` batches of one DroQ update, and the demonstrated rows of each."""
        samples = [self.sample() for _ in range(self.agent.config.utd_ratio)]
        return [self.agent.batch(vars(batch)) for batch, _ in samples], samples[-1][1]

    def pretrain(self, count: int | None = None) -> dict[str, float]:
        """The remaining ``bc_updates`` behaviour-cloning updates on the demonstrations (at most
        ``count`` of them).

        Returns:
            The mean critic_loss, q and bc_loss of the updates (empty without updates).
        """
        means = Means()
        for _ in range(self.config.bc_updates if count is None else count):
            if self.pretrained:
                break
            batch = self.demonstrations.sample(self.agent.config.batch_size, self.rng)
            means.add(self.agent.pretrain(self.agent.batch(vars(batch))))
            self.bc_updates += 1
        return means.pop()

    @property
    def updates(self) -> int:
        """The DroQ updates done: the agent's own count (its ``actor_delay`` clock)."""
        return self.agent.updates

    def learn(self, count: int = 1) -> bool:
        """``count`` DroQ updates; returns whether they crossed a ``checkpoint_interval`` (the
        driver then saves, once its own state is that of the same moment)."""
        before = self.updates
        for _ in range(count):
            info = self.agent.update(*self.sample_utd())
            self.log_means.add(info)
            self.row_means.add(info)
        interval = self.config.checkpoint_interval
        return self.updates // interval > before // interval

    # ------------------------------------------------------------------ checkpoints

    def save_checkpoint(self) -> Path:
        """Writes ``update_N.pt`` (the policy) and ``last.pt``: with :attr:`training_state`,
        also the replay file it names and everything a resume needs; returns update_N.pt."""
        path = self.checkpoints / f"update_{self.updates}.pt"
        self.agent.policy.save(path)
        last = self.checkpoints / "last.pt"
        if self.training_state is None:
            self.agent.policy.save(last)
        else:
            replay_name = f"replay-{self.updates}.npz"
            with self.lock:
                self.replay.save(self.checkpoints / replay_name)
            training = {**self.state(replay_name), **self.training_state()}
            checkpoint.save(last, {**self.agent.policy.payload(), "training": training})
            for old in self.checkpoints.glob("replay-*.npz"):
                if old.name != replay_name:
                    old.unlink()
        if self.on_checkpoint is not None:
            self.on_checkpoint(path)
        return path

    def state(self, replay_name: str) -> dict:
        """The learner's part of a resumable checkpoint (the replay is in ``replay_name``)."""
        return {
            "agent": self.agent.state_dict(),
            "rng": self.rng.bit_generator.state,
            "replay": replay_name,
            "bc_updates": self.bc_updates,
            "log_means": self.log_means.state(),
            "row_means": self.row_means.state(),
        }

    def restore(self, payload: dict) -> None:
        """Resumes from a loaded ``last.pt`` that :meth:`save_checkpoint` wrote with a
        training state, on this learner's device whichever device saved it.

        Raises:
            CheckpointError: it does not fit this learner.
        """
        path = self.checkpoints / "last.pt"
        state = payload["training"]
        checkpoint.load_weights(self.agent.actor, payload["actor"], path, "actor")
        agent = dict(state["agent"])
        agent.setdefault("updates", state.get("updates", 0))  # older: the learner kept the count
        if "generator" in agent:
            agent["generator"] = portable_generator_state(
                self.agent.generator, agent["generator"], "update"
            )
        try:
            self.agent.load_state_dict(agent)
        except (KeyError, RuntimeError, ValueError) as error:
            raise CheckpointError(f"{path}: the learner state does not fit: {error}") from None
        try:
            self.replay.load(self.checkpoints / state["replay"])
        except ReplayError as error:
            raise CheckpointError(f"{path}: {error}") from None
        self.rng.bit_generator.state = state["rng"]
        self.bc_updates = state["bc_updates"]
        self.log_means.restore(state["log_means"], self.device)
        self.row_means.restore(state["row_means"], self.device)

    # ------------------------------------------------------------------ metrics

    def progress(self, total: int | None, initial: int, unit: str) -> tqdm:
        """A progress bar (shown on a terminal only)."""
        return tqdm(total=total, initial=initial, unit=unit, disable=None, dynamic_ncols=True)

    def write_scalars(self, writer, step: int) -> None:
        """The update means since the last call, to TensorBoard's train/ group."""
        for name, value in self.log_means.pop().items():
            writer.add_scalar(f"train/{name}", value, step)

    def write_row(self, writer, columns: tuple[str, ...], row: dict) -> None:
        """Appends ``row`` to metrics.csv (``columns``, the first the step) and its numbers to
        TensorBoard (eval/ for evaluation scores, train/ for the rest)."""
        step = row[columns[0]]
        for name in columns[1:]:
            value = row.get(name, math.nan)
            if not math.isnan(value):
                group = "eval" if name.startswith(("eval", "key", "sustain")) else "train"
                writer.add_scalar(f"{group}/{name}", value, step)
        writer.flush()
        path = Path(self.config.out) / "metrics.csv"
        new = not path.exists()
        with path.open("a", newline="") as file:
            out = csv.DictWriter(file, columns)
            if new:
                out.writeheader()
            out.writerow({k: row.get(k, math.nan) for k in columns})

    def truncate_metrics(self, columns: tuple[str, ...], last: int) -> None:
        """Drops the metrics.csv rows after step ``last`` (a killed run may have logged some)."""
        path = Path(self.config.out) / "metrics.csv"
        if not path.exists():
            return
        with path.open(newline="") as file:
            rows = [r for r in csv.DictReader(file) if int(float(r[columns[0]])) <= last]
        text = io.StringIO()
        out = csv.DictWriter(text, columns)
        out.writeheader()
        out.writerows(rows)
        checkpoint.atomic_write(path, lambda f: f.write(text.getvalue().encode()))


class RateLimiter:
    """Reverb's samples-per-insert: ``samples_per_insert`` updates per stored transition
    past the warm-up, within ``tolerance`` updates either way.

    The learner's side of it: :meth:`observe` says when the graphs must hold (the learner has
    fallen more than ``tolerance`` behind) and when they may go on (it has caught up);
    :meth:`ahead` says when the learner must wait for transitions.
    """

    def __init__(self, samples_per_insert: float, warmup: int, tolerance: float):
        if samples_per_insert <= 0 or tolerance < 1:
            raise ConfigError(
                f"samples_per_insert must be > 0 and rate_tolerance >= 1, got "
                f"{samples_per_insert} and {tolerance}"
            )
        self.samples_per_insert = samples_per_insert
        self.warmup = warmup
        self.tolerance = tolerance
        self.holding = False
        self._lock = threading.Lock()

    def deficit(self, updates: int, stored: int) -> float:
        """Updates owed: K·(stored − warmup) − updates (negative: the learner is ahead)."""
        return self.samples_per_insert * max(stored - self.warmup, 0) - updates

    def ahead(self, updates: int, stored: int) -> bool:
        """Whether another update would run more than ``tolerance`` ahead of the transitions."""
        return self.deficit(updates + 1, stored) < -self.tolerance

    def observe(self, updates: int, stored: int) -> bool | None:
        """The new hold state when it changes (True: hold the graphs), else None."""
        deficit = self.deficit(updates, stored)
        with self._lock:
            if not self.holding and deficit > self.tolerance:
                self.holding = True
                return True
            if self.holding and deficit <= 0:
                self.holding = False
                return False
        return None


class LearnerWorker(threading.Thread):
    """The learner's updates in a thread of their own: the behaviour cloning, then DroQ updates
    once the warm-up's transitions are in, until ``max_updates`` (0: until stopped).

    Args:
        learner: the learner (its sources fed by another thread).
        log: takes one line for the log.
        max_updates: stop after this many updates (0: never).
        live: transitions keep coming (a rate limiter then lets the learner wait for them).
        limiter: the samples-per-insert limiter, or None to learn as fast as it can.
        on_hold: called with each new hold state of the limiter.
        report_interval: seconds between "waiting for" lines.
    """

    def __init__(
        self,
        learner: Learner,
        log: Callable[[str], None],
        max_updates: int = 0,
        live: bool = False,
        limiter: RateLimiter | None = None,
        on_hold: Callable[[bool], None] | None = None,
        report_interval: float = 10.0,
    ):
        super().__init__(name="learner", daemon=True)
        self.learner = learner
        self.log = log
        self.max_updates = max_updates
        self.live = live
        self.limiter = limiter
        self.on_hold = on_hold
        self.report_interval = report_interval
        self.stopping = threading.Event()
        self.done = threading.Event()
        self.error: BaseException | None = None

    def stop(self, timeout: float = 30.0) -> None:
        """Asks the thread to end after its current update, and waits for it."""
        self.stopping.set()
        if self.is_alive():
            self.join(timeout)

    def observe(self) -> None:
        """Lets the limiter see the replay and the updates (after a store or an update)."""
        if self.limiter is None:
            return
        change = self.limiter.observe(self.learner.updates, self.learner.stored)
        if change is not None and self.on_hold is not None:
            self.on_hold(change)

    def run(self) -> None:
        try:
            self._run()
        except BaseException as error:  # the node reports it and ends
            self.error = error
        finally:
            self.done.set()

    def _run(self) -> None:
        learner = self.learner
        if not learner.pretrained:
            while not learner.pretrained:
                info = learner.pretrain(100)  # in slices, so that a stop ends it soon
                if self.stopping.is_set():
                    return
            self.log(
                f"{learner.bc_updates} behaviour-cloning updates done (loss "
                f"{info.get('bc_loss', math.nan):.4f})"
            )
            learner.save_checkpoint()
        said = -math.inf
        while not self.stopping.is_set():
            if self.max_updates and learner.updates >= self.max_updates:
                if learner.updates % learner.config.checkpoint_interval:
                    learner.save_checkpoint()
                self.log(f"{learner.updates} updates done")
                return
            stored = learner.stored
            if not learner.ready():
                if time.monotonic() - said >= self.report_interval:
                    said = time.monotonic()
                    self.log(
                        f"waiting for {max(learner.config.warmup, 1)} transitions before the "
                        f"first update; have {learner.describe_sources()}"
                    )
                self.stopping.wait(0.05)
                continue
            if self.live and self.limiter and self.limiter.ahead(learner.updates, stored):
                self.observe()
                self.stopping.wait(0.002)
                continue
            if learner.learn(1):
                learner.save_checkpoint()
            self.observe()

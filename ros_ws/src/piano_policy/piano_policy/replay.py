"""Uniform replay that stores each observation once and no goal window at all.

Storage (per row of a stream; one stream per environment):

- the goal window is not stored: a row keeps (trajectory id, frame index) into
  :class:`GoalFrames`, which holds each distinct sequence of score frames once and rebuilds the
  (L+1)-frame window at sample time;
- binary parts (``fingering``) are packed to bits with ``np.packbits``;
- every other part (joint angles, key states, sustain, previous action, reward) stays float32,
  so a sampled observation equals the stored one bit for bit;
- the action (float32), reward, discount and a flag marking rows where a transition starts.

A transition's next observation is the next row of the same stream: an episode of T steps takes
T + 1 rows (the last holds the final observation and starts no transition). For RoboPianist's
1130-value observation this is 764 bytes per transition; like for like with robopianist-rl,
whose 1176 values include the previous action and reward, 948 bytes against its 9.4 KB of
float32 (s, a, r, d, s') rows.
"""

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from piano_policy.checkpoint import atomic_write
from piano_policy.layout import BINARY_PARTS, GOAL, ObservationLayout

_NO_ROW = -1


class ReplayError(ValueError):
    """Raised on a transition that does not fit the buffer, or an unusable saved buffer."""


class GoalFrames:
    """The score frames of the trajectories seen, each stored once, as bools.

    Episodes of the same piece share one trajectory: a window that agrees with the frames known
    at its step only appends the frames not seen yet. A window that disagrees (another piece or
    an augmented one) starts a new trajectory. Trajectories no row refers to are freed.

    Args:
        num_frames: L+1, frames per window.
        frame_size: values per frame (89).
    """

    def __init__(self, num_frames: int, frame_size: int):
        self.num_frames = num_frames
        self.frame_size = frame_size
        self._frames: list[np.ndarray | None] = []
        self._lengths: list[int] = []
        self._refs: list[int] = []
        self._by_start: dict[bytes, int] = {}

    def start(self, window: np.ndarray) -> int:
        """The trajectory whose frame 0 starts the given (L+1, F) bool window."""
        key = window.tobytes()
        if key not in self._by_start:
            self._by_start[key] = self._new(window)
        return self._by_start[key]

    def follow(self, trajectory: int, step: int, window: np.ndarray) -> int:
        """The trajectory holding ``window`` at ``step``: ``trajectory`` itself, or a fork."""
        frames, length = self._frames[trajectory], self._lengths[trajectory]
        known = frames[step : min(length, step + self.num_frames)]
        if not np.array_equal(known, window[: len(known)]):
            return self._new(np.concatenate((frames[:step], window)))
        end = step + self.num_frames
        if end > length:
            if end > len(frames):
                grown = np.zeros((2 * end, self.frame_size), bool)
                grown[:length] = frames[:length]
                self._frames[trajectory] = frames = grown
            frames[length:end] = window[length - step :]
            self._lengths[trajectory] = end
        return trajectory

    def windows(self, trajectories: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """The flat windows (B, (L+1)·F) bool at the given (trajectory, step) pairs."""
        out = np.empty((len(steps), self.num_frames, self.frame_size), bool)
        offsets = np.arange(self.num_frames)
        for trajectory in np.unique(trajectories):
            rows = trajectories == trajectory
            out[rows] = self._frames[trajectory][steps[rows, None] + offsets]
        return out.reshape(len(steps), -1)

    def retain(self, trajectory: int) -> None:
        """Counts a row that refers to ``trajectory``."""
        self._refs[trajectory] += 1

    def release(self, trajectory: int) -> None:
        """Uncounts a row; frees the trajectory when none is left."""
        self._refs[trajectory] -= 1
        if self._refs[trajectory] == 0:
            frames = self._frames[trajectory]
            key = frames[: self.num_frames].tobytes()
            if self._by_start.get(key) == trajectory:
                del self._by_start[key]
            self._frames[trajectory] = None

    @property
    def nbytes(self) -> int:
        """Bytes held by the frames."""
        return sum(f.nbytes for f in self._frames if f is not None)

    def arrays(self) -> dict[str, np.ndarray]:
        """The live trajectories as arrays, for saving."""
        live = [t for t, f in enumerate(self._frames) if f is not None]
        frames = [self._frames[t][: self._lengths[t]] for t in live]
        return {
            "goal_count": np.array(len(self._frames)),
            "goal_ids": np.array(live, np.int64),
            "goal_lengths": np.array([self._lengths[t] for t in live], np.int64),
            "goal_frames": np.concatenate(frames)
            if frames
            else np.zeros((0, self.frame_size), bool),
            "goal_starts": np.array(sorted(self._by_start.values()), np.int64),
        }

    def restore(self, arrays: dict[str, np.ndarray], references: np.ndarray) -> None:
        """Inverts :meth:`arrays`; ``references`` are the trajectory ids of the stored rows."""
        count = int(arrays["goal_count"])
        self._frames, self._lengths = [None] * count, [0] * count
        self._refs = np.bincount(references[references >= 0], minlength=count).tolist()
        starts = np.cumsum(np.concatenate(([0], arrays["goal_lengths"])))
        for t, begin, end in zip(arrays["goal_ids"], starts[:-1], starts[1:]):
            self._frames[t] = arrays["goal_frames"][begin:end].astype(bool)
            self._lengths[t] = int(end - begin)
        self._by_start = {
            self._frames[t][: self.num_frames].tobytes(): int(t) for t in arrays["goal_starts"]
        }

    def _new(self, frames: np.ndarray) -> int:
        self._frames.append(np.array(frames, bool))
        self._lengths.append(len(frames))
        self._refs.append(0)
        return len(self._frames) - 1


@dataclass
class Transitions:
    """A sampled batch: obs and next_obs (B, D), action (B, A), reward and discount (B,)."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    discount: np.ndarray
    next_obs: np.ndarray


def concatenate(parts: list[Transitions]) -> Transitions:
    """The transitions of ``parts`` as one batch, in order."""
    return Transitions(
        **{
            name: np.concatenate([getattr(part, name) for part in parts])
            for name in Transitions.__annotations__
        }
    )


def sample_mixed(
    own: "ReplayBuffer",
    demonstrations: "ReplayBuffer | None",
    batch_size: int,
    demo_ratio: float,
    rng: np.random.Generator,
) -> tuple[Transitions, int]:
    """A batch whose first round(demo_ratio · batch_size) rows come from ``demonstrations`` and
    the rest from ``own`` (RLPD's symmetric sampling for demo_ratio = 0.5), and how many rows
    that is; without demonstrations, all rows come from ``own``.

    Raises:
        ReplayError: a replay that must give rows holds no transition.
    """
    if demonstrations is None:
        return own.sample(batch_size, rng), 0
    demo = round(demo_ratio * batch_size)
    parts = [(demonstrations, demo), (own, batch_size - demo)]
    return concatenate([replay.sample(count, rng) for replay, count in parts if count]), demo


class ReplayBuffer:
    """Uniform replay over streams of observations (one stream per environment).

    Feed each stream in time order: :meth:`add` for every step, :meth:`close` with the final
    observation when an episode ends, :meth:`abandon` when it is cut without one.

    Args:
        layout: the flat observation layout.
        action_dim: |A|.
        capacity: rows in all (about one per transition), split evenly over the streams.
        num_streams: environments feeding the buffer.
    """

    def __init__(
        self, layout: ObservationLayout, action_dim: int, capacity: int, num_streams: int = 1
    ):
        rows = math.ceil(capacity / max(num_streams, 1))
        if num_streams < 1 or rows < 2:
            raise ReplayError(
                f"need >= 1 stream and >= 2 rows per stream, got capacity {capacity} for "
                f"{num_streams} streams"
            )
        self.layout = layout
        self.action_dim = action_dim
        self.num_streams = num_streams
        self.rows = rows
        names = [name for name, _ in layout.parts]
        self._binary = [n for n in names if n in BINARY_PARTS]
        self._continuous = [n for n in names if n not in BINARY_PARTS and n != GOAL]
        self._binary_size = sum(
            layout.slices[n].stop - layout.slices[n].start for n in self._binary
        )
        continuous_size = sum(
            layout.slices[n].stop - layout.slices[n].start for n in self._continuous
        )
        shape = (num_streams, rows)
        self._arrays = {
            "continuous": np.zeros((*shape, continuous_size), np.float32),
            "binary": np.zeros((*shape, (self._binary_size + 7) // 8), np.uint8),
            "trajectory": np.full(shape, _NO_ROW, np.int32),
            "goal_step": np.zeros(shape, np.int32),
            "action": np.zeros((*shape, action_dim), np.float32),
            "reward": np.zeros(shape, np.float32),
            "discount": np.zeros(shape, np.float32),
            "starts": np.zeros(shape, bool),
        }
        self._streams = {
            "position": np.zeros(num_streams, np.int64),
            "filled": np.zeros(num_streams, np.int64),
            "open": np.full(num_streams, _NO_ROW, np.int64),
            "cursor": np.full((num_streams, 2), _NO_ROW, np.int64),
        }
        self.goal = GoalFrames(layout.num_frames, layout.frame_size) if layout.has_goal else None
        self._transitions = 0

    def __len__(self) -> int:
        """Transitions that can be sampled."""
        return self._transitions

    @property
    def row_bytes(self) -> int:
        """Bytes stored per row, goal frames aside."""
        return sum(a.itemsize * math.prod(a.shape[2:]) for a in self._arrays.values())

    @property
    def bytes_per_transition(self) -> float:
        """Row bytes plus the goal frames shared out over the stored rows."""
        goal = self.goal.nbytes if self.goal else 0
        return self.row_bytes + goal / max(int(self._streams["filled"].sum()), 1)

    def add(
        self, stream: int, obs: np.ndarray, action: np.ndarray, reward: float, discount: float
    ) -> None:
        """Stores step t of ``stream``: obs s_t, action a_t, reward r_t and discount d_t.

        The transition becomes sampleable once s_{t+1} arrives (the next add or close).

        Raises:
            ReplayError: a value does not fit the layout or the action size.
        """
        action = np.asarray(action, np.float32)
        if action.shape != (self.action_dim,):
            raise ReplayError(f"action must have shape ({self.action_dim},), got {action.shape}")
        slot = self._write(stream, obs)
        self._link(stream)
        arrays = self._arrays
        arrays["action"][stream, slot] = action
        arrays["reward"][stream, slot] = reward
        arrays["discount"][stream, slot] = discount
        self._streams["open"][stream] = slot

    def close(self, stream: int, final_obs: np.ndarray) -> None:
        """Ends the episode of ``stream``: ``final_obs`` follows its last step.

        Raises:
            ReplayError: the stream has no step waiting for its next observation.
        """
        if self._streams["open"][stream] == _NO_ROW:
            raise ReplayError(f"stream {stream} has no step to close")
        slot = self._write(stream, final_obs)
        self._link(stream)
        self._arrays["action"][stream, slot] = 0.0
        self._arrays["reward"][stream, slot] = 0.0
        self._arrays["discount"][stream, slot] = 0.0
        self.abandon(stream)

    def abandon(self, stream: int) -> None:
        """Ends the episode of ``stream`` without a final observation (its last step is lost)."""
        self._streams["open"][stream] = _NO_ROW
        self._streams["cursor"][stream] = _NO_ROW

    def sample(self, batch_size: int, rng: np.random.Generator) -> Transitions:
        """``batch_size`` transitions drawn uniformly with replacement.

        Raises:
            ReplayError: the buffer holds no transition yet.
        """
        if not self._transitions:
            raise ReplayError("the replay buffer holds no complete transition yet")
        filled = self._streams["filled"]
        ends = np.cumsum(filled)
        streams, slots = [], []
        missing = batch_size
        while missing:  # rejection keeps the draw uniform over rows that start a transition
            flat = rng.integers(0, ends[-1], 2 * missing + 8)
            stream = np.searchsorted(ends, flat, side="right")
            slot = flat - (ends[stream] - filled[stream])
            keep = self._arrays["starts"][stream, slot]
            streams.append(stream[keep][:missing])
            slots.append(slot[keep][:missing])
            missing -= len(streams[-1])
        return self._gather(np.concatenate(streams), np.concatenate(slots))

    def transitions(self) -> Transitions:
        """Every sampleable transition, stream by stream in row order (time order until a
        stream wraps around)."""
        stream, slot = np.nonzero(self._arrays["starts"])
        return self._gather(stream, slot)

    def arrays(self) -> dict[str, np.ndarray]:
        """The buffer's state as named arrays (only the rows written so far)."""
        used = int(self._streams["filled"].max())
        state = {name: array[:, :used] for name, array in self._arrays.items()}
        state.update(self._streams)
        state["meta"] = np.array(
            [self.layout.size, self.action_dim, self.num_streams, self.rows], np.int64
        )
        state["layout"] = np.array(repr(self.layout.parts))
        if self.goal:
            state.update(self.goal.arrays())
        return state

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Loads :meth:`arrays` of a buffer with the same layout, action size and shape.

        Raises:
            ReplayError: the saved buffer differs in any of those.
        """
        expected = [self.layout.size, self.action_dim, self.num_streams, self.rows]
        try:
            meta, layout = state["meta"].tolist(), str(state["layout"])
        except KeyError as error:
            raise ReplayError(f"not a saved replay buffer (no {error})") from None
        if meta != expected or layout != repr(self.layout.parts):
            raise ReplayError(
                f"saved replay (obs size, action size, streams, rows) {meta} with parts "
                f"{layout} does not fit this buffer's {expected} with {self.layout.parts}"
            )
        for name, array in self._arrays.items():
            array.fill(_NO_ROW if name == "trajectory" else 0)
            array[:, : state[name].shape[1]] = state[name]
        for name, array in self._streams.items():
            array[...] = state[name]
        if self.goal:
            self.goal.restore(state, self._arrays["trajectory"])
        self._transitions = int(self._arrays["starts"].sum())

    def save(self, path: str | os.PathLike) -> None:
        """Atomically writes :meth:`arrays` to an ``.npz`` file."""
        atomic_write(path, lambda file: np.savez(file, **self.arrays()))

    def load(self, path: str | os.PathLike) -> None:
        """Restores a buffer written by :meth:`save`.

        Raises:
            ReplayError: unreadable, or from another buffer shape.
        """
        try:
            with np.load(Path(path), allow_pickle=False) as saved:
                state = {name: saved[name] for name in saved.files}
        except (OSError, ValueError, EOFError) as error:
            raise ReplayError(f"{path} is not a readable replay file: {error}") from None
        self.restore(state)

    def _write(self, stream: int, obs: np.ndarray) -> int:
        obs = self.layout.check(obs)
        if obs.ndim != 1:
            raise ReplayError(f"one observation at a time, got shape {obs.shape}")
        slices = self.layout.slices
        binary = np.concatenate([obs[slices[n]] for n in self._binary]) if self._binary else None
        window = obs[slices[GOAL]].reshape(self.layout.num_frames, -1) if self.goal else None
        for name, values in (("binary parts", binary), (GOAL, window)):
            if values is not None and not ((values == 0) | (values == 1)).all():
                raise ReplayError(f"the {name} of an observation must be 0 or 1")
        streams, arrays = self._streams, self._arrays
        slot = int(streams["position"][stream])
        if streams["filled"][stream] == self.rows:
            self._transitions -= int(arrays["starts"][stream, slot])
            arrays["starts"][stream, slot] = False
            if self.goal:
                self.goal.release(int(arrays["trajectory"][stream, slot]))
        arrays["continuous"][stream, slot] = np.concatenate(
            [obs[slices[n]] for n in self._continuous]
        )
        if binary is not None:
            arrays["binary"][stream, slot] = np.packbits(binary.astype(bool))
        if self.goal:
            trajectory, step = streams["cursor"][stream]
            if trajectory == _NO_ROW:
                trajectory, step = self.goal.start(window > 0.5), 0
            else:
                trajectory, step = self.goal.follow(trajectory, step + 1, window > 0.5), step + 1
            self.goal.retain(trajectory)
            arrays["trajectory"][stream, slot], arrays["goal_step"][stream, slot] = (
                trajectory,
                step,
            )
            streams["cursor"][stream] = trajectory, step
        streams["position"][stream] = (slot + 1) % self.rows
        streams["filled"][stream] = min(streams["filled"][stream] + 1, self.rows)
        return slot

    def _gather(self, stream: np.ndarray, slot: np.ndarray) -> Transitions:
        arrays = self._arrays
        return Transitions(
            obs=self._observations(stream, slot),
            action=arrays["action"][stream, slot],
            reward=arrays["reward"][stream, slot],
            discount=arrays["discount"][stream, slot],
            next_obs=self._observations(stream, (slot + 1) % self.rows),
        )

    def _link(self, stream: int) -> None:
        """Marks the stream's waiting step as a transition: its next observation just arrived."""
        previous = self._streams["open"][stream]
        if previous != _NO_ROW:
            self._arrays["starts"][stream, previous] = True
            self._transitions += 1

    def _observations(self, stream: np.ndarray, slot: np.ndarray) -> np.ndarray:
        out = np.empty((len(slot), self.layout.size), np.float32)
        slices = self.layout.slices
        continuous = self._arrays["continuous"][stream, slot]
        start = 0
        for name in self._continuous:
            width = slices[name].stop - slices[name].start
            out[:, slices[name]] = continuous[:, start : start + width]
            start += width
        if self._binary:
            bits = np.unpackbits(self._arrays["binary"][stream, slot], axis=1)
            start = 0
            for name in self._binary:
                width = slices[name].stop - slices[name].start
                out[:, slices[name]] = bits[:, start : start + width]
                start += width
        if self.goal:
            out[:, slices[GOAL]] = self.goal.windows(
                self._arrays["trajectory"][stream, slot], self._arrays["goal_step"][stream, slot]
            )
        return out

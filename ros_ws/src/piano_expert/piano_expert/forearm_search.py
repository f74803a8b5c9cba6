"""The expert with its forearm commands searched through a copy of the simulation as it plays.

The expert plans its forearms on a model of the slides alone; whether the fingers then sound
their keys depends on the whole hand, its servos and its contacts, and in leaps the plan often
leaves a thumb short. At the first step of every window of ``window`` steps, ``ForearmSearch``
takes the state of the simulation being played, tries offsets to both forearms' tx commands
over the window by the cross-entropy method (``samples`` candidates a round, ``iterations``
rounds, drawn around the best so far), plays each candidate with the expert from that state on
its own copy of the scene through the window and ``extra`` steps beyond, and keeps the offsets
whose steps score the highest mean key F1 (the evaluation's per-frame F1), the unchanged plan
included: a window never scores less than the expert's own on the copy. A window the plan
plays perfectly is not searched. With ``robust_rollouts`` R > 0 a candidate scores the mean of
R + 1 plays: as given, and with its offsets moved by N(0, ``robust_noise``²) at every step
(the same moves for every candidate of a window, drawn apart from the candidates, so R changes
none of them), so that it wins by a gain that survives a player which does not reproduce it
to the last bit.

The search needs the full state of the simulation (``PianoPhysics.snapshot``), so it plays
in-process only. The copy predicts exactly what the played simulation will do when it applies
the commands as given (``PianoEnv.step_command``); a step that moves them even in their last
bits makes the predictions drift, the closed loop being chaotic, which is why the search
starts again from the measured state every window instead of replaying a rehearsal.
"""

import dataclasses
from dataclasses import dataclass

import numpy as np

from piano_eval.metrics import precision_recall_f1
from piano_expert.errors import ExpertError
from piano_expert.expert import Expert
from piano_sim.physics import PianoPhysics


@dataclass(frozen=True)
class SearchConfig:
    """Settings of the forearm search (times in control steps, lengths in m)."""

    window: int = 10
    """Steps whose forearm commands one search sets."""
    extra: int = 4
    """Steps after the window that are scored too: a window's offsets must not spoil the next."""
    samples: int = 12
    """Candidates per round."""
    iterations: int = 3
    """Rounds per window."""
    spread: float = 0.03
    """Standard deviation (m) of the first round's offsets."""
    elite_fraction: float = 0.25
    """Share of a round's best candidates (at least two) the next round is drawn around."""
    min_spread: float = 0.003
    """Least standard deviation (m) of the next round's offsets, so that it keeps exploring."""
    seed: int = 0
    """Seeds the candidates' generator: the same seed plays the same episode."""
    robust_rollouts: int = 0
    """Plays per candidate besides the unmoved one, its offsets moved by robust_noise."""
    robust_noise: float = 0.002
    """Standard deviation (m) of those moves, drawn per step and hand."""

    @classmethod
    def from_settings(cls, settings) -> "SearchConfig":
        """The config of NAME=VALUE strings (e.g. "samples=24"), each value of its field's
        type; the defaults elsewhere.

        Raises:
            ExpertError: a setting names no field or has no value of its type.
        """
        types = {field.name: type(field.default) for field in dataclasses.fields(cls)}
        values = {}
        for setting in settings:
            name, equals, value = setting.partition("=")
            if name not in types or not equals:
                raise ExpertError(
                    f"search setting {setting!r} is not NAME=VALUE of {', '.join(types)}"
                )
            try:
                values[name] = types[name](value)
            except ValueError:
                raise ExpertError(
                    f"search setting {setting!r}: {value!r} is not of type {types[name].__name__}"
                ) from None
        return cls(**values)

    def __post_init__(self):
        """Checks the values."""
        for name in ("window", "samples", "iterations"):
            if getattr(self, name) < 1:
                raise ExpertError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("extra", "spread", "min_spread", "robust_rollouts", "robust_noise"):
            if getattr(self, name) < 0:
                raise ExpertError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.elite_fraction <= 1:
            raise ExpertError(f"elite_fraction must be in (0, 1], got {self.elite_fraction}")


class ForearmSearch:
    """Plays like ``Expert.act``, its forearm commands searched window by window.

    Attributes:
        expert: the expert played, whose forearm offsets the search sets.
        offsets: (T + 1, 2) the forearm_tx offsets (right, left) chosen so far.
        scores: per window searched, (its first step, the plan's mean key F1 over its scored
            steps, the chosen offsets').
    """

    def __init__(self, expert: Expert, physics: PianoPhysics, config: SearchConfig | None = None):
        """Watches ``physics``, the simulation that will be played (read, never stepped).

        Args:
            expert: the expert, built for ``physics``' scene and the piece played.
            physics: the played simulation; the search steps a copy of its scene.
            config: the search's settings; defaults if None.
        """
        self.expert = expert
        self.config = config or SearchConfig()
        self.watched = physics
        self.copy = PianoPhysics(physics.config, physics.control_timestep)
        self._goal_keys = np.asarray(expert.trajectory.keys, bool)
        self.restart()

    def restart(self) -> None:
        """Forgets the offsets and reseeds the candidates: the next episode plays as the first
        (``act`` calls it at step 0)."""
        self.offsets = np.zeros(self.expert.plan.forearm_command.shape[:2])
        self.scores: list[tuple[int, float, float]] = []
        self._rng = np.random.default_rng(self.config.seed)
        self.expert.shift_forearms(self.offsets)

    def act(self, step: int, joint_positions: np.ndarray) -> np.ndarray:
        """The expert's command of ``step``, searching the window that starts there first.

        ``joint_positions`` must be the watched simulation's, as for ``Expert.act``. Step 0
        starts a new episode (``restart``).
        """
        if step == 0:
            self.restart()
        if step % self.config.window == 0 and step < len(self.expert):
            self._search(step)
        return self.expert.act(step, joint_positions)

    def _search(self, start: int) -> None:
        config = self.config
        end = min(start + config.window, len(self.expert))
        scored_end = min(end + config.extra, len(self.expert))
        snapshot = self.watched.snapshot()
        width = end - start
        moves = np.zeros((1, width, 2))  # the candidate as given, then its moved plays
        if config.robust_rollouts:
            noise = np.random.default_rng((config.seed, start)).standard_normal(
                (config.robust_rollouts, width, 2)
            )
            moves = np.concatenate([moves, config.robust_noise * noise])

        def score(offsets):
            return np.mean([self._score(snapshot, start, scored_end, offsets + m) for m in moves])

        planned = score(np.zeros((width, 2)))
        best, best_offsets = planned, np.zeros((width, 2))
        mean, spread = np.zeros((width, 2)), np.full((width, 2), config.spread)
        elite = max(2, round(config.elite_fraction * config.samples))
        for _ in range(config.iterations if planned < 1.0 else 0):  # nothing beats a full score
            candidates = mean + spread * self._rng.standard_normal((config.samples, width, 2))
            scores = np.array([score(offsets) for offsets in candidates])
            order = np.argsort(-scores, kind="stable")
            if scores[order[0]] > best:
                best, best_offsets = scores[order[0]], candidates[order[0]]
            chosen = candidates[order[:elite]]
            mean, spread = chosen.mean(axis=0), chosen.std(axis=0) + config.min_spread
        self.offsets[start:end] = best_offsets
        self.expert.shift_forearms(self.offsets)
        self.scores.append((start, planned, best))

    def _score(self, snapshot, start: int, end: int, offsets: np.ndarray) -> float:
        """Mean key F1 of steps [start, end) played on the copy with ``offsets`` there."""
        trial = self.offsets.copy()
        trial[start : start + len(offsets)] = offsets
        self.expert.shift_forearms(trial)
        self.copy.restore(snapshot)
        pressed = np.zeros((end - start, self._goal_keys.shape[1]), bool)
        for row, step in enumerate(range(start, end)):
            self.copy.step(self.expert.act(step, self.copy.joint_positions))
            pressed[row] = self.copy.key_activation
        return precision_recall_f1(self._goal_keys[start:end], pressed)[2]

"""Distillation of the scripted expert into an actor by DAgger (``ros2 run piano_policy distill``).

Round 0 records the teacher's own episodes, executed with small seeded Gaussian noise on its
canonical commands for coverage and labelled with its clean commands (DART). Each later round
plays the current student (the first episode deterministic, the others noisy), executing the
teacher's command instead at a share beta of the steps (halved every round) so that an early
student that falls off the piece still visits the states the piece passes through; every step
is labelled with the teacher's clean command at the state visited. All rounds' labels are kept,
and the actor is trained on the whole aggregate each round.

The teacher (``piano_expert.expert.Expert``) acts from the step and the measured joint
positions alone and keeps no state between calls, so any visited state can be relabelled. The
``search`` teacher plays one clean episode with ``piano_expert.forearm_search`` first and then
keeps the forearm offsets it found: the expert with those offsets is as cheap as the plan and,
on the search's path, plays exactly what the search played (its offsets are kept in the
run's ``teachers/``; ``search_settings`` set its ``SearchConfig``, e.g. a robust search).
With ``residual_scale`` the student is a residual player over the plan
(``piano_policy.residual``) and learns the teacher's command minus the plan's.

The actor regresses its deterministic output tanh(mean) onto the teacher's canonical commands:
the actuators are a linear map of canonical actions, so an error there is an error of the
command itself, while the pre-tanh mean against atanh of clipped targets would weigh most the
commands at the ends of their ranges (a third of them here), where anything beyond the end is
clipped to the same command. Each dimension's squared error is divided by the variance of its
labels in round 0 (``target_weighting="std"``): a forearm slide's centimetre, which decides the
key, is a few hundredths of its canonical range. The sustain pedal is a classification (binary
cross-entropy of the pre-tanh mean as the logit of "down"). The joint positions are
standardised with round 0's statistics while training, folded into the first layer when the
actor is saved, so a checkpoint is a plain actor that ``Policy.from_checkpoint`` and the policy
node load. The learning rate decays by a cosine over each round's updates.

Every round the deterministic student plays the piece (seed 0) and its key and pedal
precision, recall and F1 (``piano_eval``) go to ``metrics.csv``; its actor is saved as
``rounds/round_NN.pt``, the best by key F1 as ``best.pt``. ``--resume`` continues after the
last finished round: its labels (``data/round_NN.npz``), weights and statistics are in
``state.pt``, and each round's random numbers come from (seed, round) alone, so a resumed run
ends as the uninterrupted one.

A generalist run names a folder of pieces as its piece (``ros2 run piano_score pieces``
writes one): each episode plays the next of its pieces in an order drawn from the seed, and
each round's evaluation is the mean over ``evaluation_pieces`` of them, spread over the list
(training pieces: held-out music is judged elsewhere). The notes the teacher cannot finger
are left out of its labels and counted in ``metrics.csv`` (``skipped_notes``).

    ros2 run piano_policy distill --piece twinkle --encoder rnn --out runs/distill_twinkle
    ros2 run piano_policy distill --piece runs/pieces/train --out runs/generalist
"""

import argparse
import copy
import csv
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from piano_eval.episodes import SCORE_NAMES
from piano_policy import checkpoint
from piano_policy.config import ConfigError, from_dict, to_dict
from piano_policy.envs import PIANO, EnvSpecError, make_env, parse_options
from piano_policy.layout import GOAL, ObservationLayout
from piano_policy.learner import DEVICES, resolve_device
from piano_policy.networks import Actor, NetworkConfig
from piano_policy.policy import Policy
from piano_policy.residual import (
    ExpertBase,
    Residual,
    corrected_command,
    search_offsets,
    zero_correction,
)
from piano_policy.transitions import to_canonical
from piano_score.pieces_cli import MANIFEST
from piano_sim.actions import actuator_to_canonical, canonical_to_actuator
from piano_sim.hands import FOREARM_DOFS

JOINT_PARTS = ("lh_shadow_hand/joints_pos", "rh_shadow_hand/joints_pos")
MIN_JOINT_STD = 0.01  # rad or m: a joint the teacher hardly moves is not blown up
MIN_TARGET_STD = 0.05  # canonical: nor is a command it hardly changes weighed without bound
FINAL_LR_FRACTION = 0.02  # where each round's cosine decay ends
STATE_FORMAT = "piano_policy.distill/1"
METRICS = (
    "round",
    "labels",
    "new_labels",
    "beta",
    "skipped_notes",
    "loss",
    *SCORE_NAMES,
    "collect_s",
    "train_s",
    "eval_s",
    "cpu_s",
)
NOISED_JOINTS = ("all", "forearm")
"""the choices of DistillConfig.noised_joints"""
WEIGHTINGS = ("std", "episode", "none")
"""the target weightings of DistillConfig.target_weighting"""
EVALUATIONS = ("round", "updates", *SCORE_NAMES)
"""the columns of evaluations.csv: every evaluation of the student, mid-round ones included"""


COUNTS = (
    "rounds",
    "episodes_per_round",
    "updates_per_round",
    "batch_size",
    "evaluation_pieces",
    "evaluations_per_round",
)
"""the settings that count something, each >= 1"""


@dataclass(frozen=True)
class DistillConfig:
    """The settings of a distillation run (saved with it; a resume must use the same)."""

    piece: str = "twinkle"
    """the piece (a name or file of piano_score.music), or a directory written by
    ``ros2 run piano_score pieces``: a generalist run over all the pieces its pieces.json lists"""
    evaluation_pieces: int = 4
    """a generalist run's evaluation plays this many of its pieces, spread evenly over the list"""
    evaluations_per_round: int = 1
    """the student is scored after every 1/K of a round's updates (``evaluations.csv``), and
    ``best.pt`` is the best of all; the round's row in ``metrics.csv`` is its last"""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """the student's architecture"""
    rounds: int = 8
    """DAgger rounds, round 0 (the teacher's own episodes) included"""
    episodes_per_round: int = 8
    """episodes recorded per round"""
    noise: tuple[float, ...] = (0.03, 0.1)
    """std of the Gaussian noise on the executed canonical actions; the noisy episodes of a
    round cycle through these scales (the first episode of a round has none)"""
    beta: float = 0.5
    """share of the steps of round 1 that execute the teacher's command; halved every round"""
    updates_per_round: int = 5000
    """Adam steps on the aggregate per round"""
    batch_size: int = 256
    lr: float = 1e-3
    """initial learning rate of each round (cosine decay to 2 % of it)"""
    joint_noise: float = 0.0
    """std of the Gaussian noise added to the standardised joint positions of each training
    batch, so that the student reads the goal rather than copying the pose it is in"""
    noised_joints: Literal["all", "forearm"] = "all"
    """the joints the noise is added to: all, or the forearm slides alone"""
    average_decay: float = 0.0
    """decay of an exponential moving average of the student's weights over all updates; the
    average is the student that plays, is scored and is saved (0: the trained weights)"""
    target_weighting: Literal["std", "episode", "none"] = "std"
    """weigh each command's squared error by 1 / its variance in round 0 (``std``), by 1 / its
    variance within round 0's episodes (``episode``: the spread within a piece, not across a
    generalist's pieces), or all alike"""
    teacher: Literal["plan", "search"] = "plan"
    """the expert's plan, or the plan with the forearm offsets its search finds in one episode"""
    search_settings: tuple[str, ...] = ()
    """NAME=VALUE settings of the search teacher's ``SearchConfig`` (e.g. robust_rollouts=2)"""
    residual_scale: float = 0.0
    """> 0: the student is a residual player over the expert's plan (``piano_policy.residual``,
    this scale): it learns the teacher's command minus the plan's, in units of the scale"""
    env_options: tuple[str, ...] = ()
    """KEY=VALUE options of the piano env"""
    seed: int = 0

    def __post_init__(self):
        for name in COUNTS:
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.noise or min(self.noise) < 0:
            raise ConfigError(f"noise needs one or more scales >= 0, got {self.noise}")
        if not 0 <= self.beta <= 1:
            raise ConfigError(f"beta must be in [0, 1], got {self.beta}")
        if self.lr <= 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")
        if self.joint_noise < 0:
            raise ConfigError(f"joint_noise must be >= 0, got {self.joint_noise}")
        if self.noised_joints not in NOISED_JOINTS:
            raise ConfigError(f"unknown noised_joints {self.noised_joints!r}")
        if not 0 <= self.average_decay < 1:
            raise ConfigError(f"average_decay must be in [0, 1), got {self.average_decay}")
        if self.target_weighting not in WEIGHTINGS:
            raise ConfigError(f"unknown target_weighting {self.target_weighting!r}")
        if self.teacher not in ("plan", "search"):
            raise ConfigError(f"unknown teacher {self.teacher!r}: use plan or search")
        if self.search_settings:
            if self.teacher != "search":
                raise ConfigError("search_settings set the search teacher's: use teacher search")
            self.search_config()  # checks them
        if self.residual_scale:
            Residual(self.residual_scale)  # checks the scale
            if self.target_weighting != "none":
                raise ConfigError(
                    "a residual student's labels are corrections, 0 wherever the teacher plays "
                    "the plan: weigh them alike (target_weighting none)"
                )

    def search_config(self):
        """The search teacher's ``SearchConfig``.

        Raises:
            ConfigError: a search setting names no field or has no value of its type.
        """
        from piano_expert.errors import ExpertError
        from piano_expert.forearm_search import SearchConfig

        try:
            return SearchConfig.from_settings(self.search_settings)
        except ExpertError as error:
            raise ConfigError(str(error)) from None

    def beta_of(self, round_index: int) -> float:
        """The share of teacher-executed steps in a round (1 in round 0)."""
        return 1.0 if round_index == 0 else self.beta * 0.5 ** (round_index - 1)

    def noise_of(self, episode: int) -> float:
        """The noise scale of a round's episode: none for the first, then the scales in turn."""
        return 0.0 if episode == 0 else self.noise[(episode - 1) % len(self.noise)]


def round_seed(seed: int, round_index: int, stream: int) -> int:
    """The seed of one of a round's random streams (0 collection, 1 training)."""
    sequence = np.random.SeedSequence(seed, spawn_key=(round_index, stream))
    return int(sequence.generate_state(1, np.uint32)[0])


class Teacher:
    """The expert of the env's piece, asked for canonical commands at any visited state.

    Args:
        env: the ``piano_sim.env.PianoEnv`` played.
        kind: ``plan``, or ``search`` (plays one clean episode with the forearm search first).
        residual_scale: > 0: its labels are the corrections a residual of this scale makes to
            the plan (:meth:`label`).
        offsets_file: where the search teacher's offsets are kept (``.npy``): read when it
            exists, else written after the search (a resumed run does not search again).
        search: the search teacher's ``SearchConfig``; its defaults if None.

    Raises:
        ConfigError: the offsets file is unreadable, or of another length of piece.
    """

    def __init__(
        self,
        env,
        kind: str,
        residual_scale: float = 0.0,
        offsets_file: Path | None = None,
        search=None,
    ):
        self.env = env
        trajectory = env.task.trajectory
        offsets = teacher_offsets(env, offsets_file, search) if kind == "search" else None
        # the expert a residual player of the same teacher corrects
        self.base = ExpertBase(trajectory, env.physics, offsets)
        self.residual_scale = residual_scale
        # the expert a residual student corrects: the plan
        self.plan = ExpertBase(trajectory, env.physics) if residual_scale else None

    @property
    def skipped_notes(self) -> int:
        """Notes the expert cannot finger (not played, not taught)."""
        return len(self.base.expert.skipped_notes)

    def command(self, step: int) -> np.ndarray:
        """The actuator command (A,) for the env's current state at ``step``."""
        return self.base.command(step, self.env.physics.joint_positions)

    def plan_command(self, step: int) -> np.ndarray | None:
        """The plan's actuator command (A,) for the env's current state at ``step``, which a
        residual student corrects; None for a plain student."""
        if self.plan is None:
            return None
        return self.plan.command(step, self.env.physics.joint_positions)

    def label(self, command: np.ndarray, plan: np.ndarray | None) -> np.ndarray:
        """What the student learns for the teacher's ``command``: the canonical command, or a
        residual's correction of the ``plan``'s command at the same state (the difference of
        the two canonical commands over the scale, clipped to [-1, 1])."""
        ctrl_range = self.env.physics.ctrl_range
        if plan is None:
            return to_canonical(command, ctrl_range)
        difference = actuator_to_canonical(command, ctrl_range) - actuator_to_canonical(
            plan, ctrl_range
        )
        return np.clip(difference / self.residual_scale, -1.0, 1.0)


def teacher_offsets(env, file: Path | None, search=None) -> np.ndarray:
    """The search teacher's forearm offsets of ``env``'s piece: read from ``file`` where it
    exists, else searched (``SearchConfig`` ``search``) in one clean episode of ``env`` and
    written there."""
    if file is not None and file.exists():
        try:
            return np.load(file, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise ConfigError(f"{file} holds no forearm offsets: {error}") from None
    offsets = search_offsets(env, search)
    if file is not None:
        checkpoint.atomic_write(file, lambda stream: np.save(stream, offsets))
    return offsets


def record_episode(
    env, teacher: Teacher, student: Policy | None, noise: float, beta: float, rng
) -> tuple[np.ndarray, np.ndarray]:
    """Plays one episode and labels every state it visits with the teacher's command.

    Each step executes the teacher's canonical command with probability ``beta`` (always
    without a student), else the student's deterministic one, plus N(0, noise²) on each
    dimension of the canonical command, clipped; an unperturbed teacher step applies its
    command as given.

    Returns:
        The flat observations (T, D) float32 and the teacher's labels (T, A): its canonical
        commands, or a residual student's corrections (``Teacher.label``).
    """
    ctrl_range = env.physics.ctrl_range
    observation = env.flatten(env.reset(seed=0)[0])
    observations, labels = [], []
    for step in range(env.num_steps):
        command, plan = teacher.command(step), teacher.plan_command(step)
        label = teacher.label(command, plan)
        observations.append(observation)
        labels.append(label)
        by_teacher = student is None or rng.random() < beta
        plain = plan is None  # a plain student's action is the canonical command
        if plain:
            action = label if by_teacher else student.act(observation)
        else:
            if not by_teacher:
                correction = student.act(observation)
                command = corrected_command(plan, correction, teacher.residual_scale, ctrl_range)
            action = to_canonical(command, ctrl_range)
        if noise > 0:
            action = action + noise * rng.standard_normal(action.shape)
        if noise > 0 or (plain and not by_teacher):
            command = canonical_to_actuator(action, ctrl_range)
        result, _, terminated, truncated, _ = env.step_command(command)
        observation = env.flatten(result)
        if terminated or truncated:
            break
    return np.array(observations, np.float32), np.array(labels, np.float32)


@dataclass
class Statistics:
    """Round 0's statistics: the observation standardisation and the command weights."""

    obs_mean: torch.Tensor
    obs_std: torch.Tensor
    target_weights: torch.Tensor

    @classmethod
    def of(
        cls,
        layout: ObservationLayout,
        obs: np.ndarray,
        labels: np.ndarray,
        weighting: str,
        lengths: list[int] | None = None,
    ) -> "Statistics":
        """Joint positions standardised (other parts, 0..1 already, left as they are); the
        commands weighed by their inverse variance, over all ``labels`` or pooled within the
        episodes of ``lengths`` steps each (normalised to mean 1), the pedal by 1."""
        mean, std = np.zeros(layout.size), np.ones(layout.size)
        columns = joint_columns(layout)
        mean[columns] = obs[:, columns].mean(axis=0)
        std[columns] = np.maximum(obs[:, columns].std(axis=0), MIN_JOINT_STD)
        weights = np.ones(labels.shape[1] - 1)
        if weighting != "none":
            commands = labels[:, :-1]
            if weighting == "episode":
                episodes = np.split(commands, np.cumsum(lengths or [len(commands)])[:-1])
                commands = np.concatenate([e - e.mean(axis=0) for e in episodes])
            weights = 1.0 / np.maximum(commands.std(axis=0), MIN_TARGET_STD) ** 2
            weights /= weights.mean()
        as_tensor = lambda a: torch.tensor(a, dtype=torch.float32)  # noqa: E731
        return cls(as_tensor(mean), as_tensor(std), as_tensor(weights))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def joint_columns(layout: ObservationLayout, joints: str = "all") -> np.ndarray:
    """The columns of the flat observation that hold joint positions: all of them, or the
    forearm slides' alone (``forearm``: the last of each hand's joints)."""
    first = -len(FOREARM_DOFS) if joints == "forearm" else 0
    return np.concatenate([np.arange(layout.size)[layout.slices[p]][first:] for p in JOINT_PARTS])


def first_layer(actor: Actor, layout: ObservationLayout) -> tuple[torch.nn.Linear, np.ndarray]:
    """The Linear layer that reads the joint positions, and its input column of each of
    ``joint_columns``: the MLP's first layer reads the flat observation, a sequence encoder's
    reads (sequence feature, static part)."""
    linear, joints = actor.trunk[0], joint_columns(layout)
    if actor.encoder.sequence is None:
        return linear, joints
    goal = layout.slices[GOAL]
    static = np.concatenate([np.arange(goal.start), np.arange(goal.stop, layout.size)])
    return linear, actor.encoder.sequence.out_size + np.searchsorted(static, joints)


def folded_policy(policy: Policy, stats: Statistics) -> Policy:
    """A copy of ``policy`` on the CPU, trained on standardised observations, that reads raw
    ones: the standardisation folded into the first layer that reads the joints."""
    actor = copy.deepcopy(policy.actor).cpu().eval()
    folded = Policy(policy.layout, policy.network, actor, policy.residual)
    linear, columns = first_layer(folded.actor, folded.layout)
    joints = joint_columns(policy.layout)
    with torch.no_grad():
        scale = 1.0 / stats.obs_std[joints]
        weight = linear.weight[:, columns]
        linear.bias -= weight @ (stats.obs_mean[joints] * scale)
        linear.weight[:, columns] = weight * scale
    return folded


def average_into(average: torch.nn.Module, model: torch.nn.Module, decay: float, done: int):
    """One step of the weights' moving average after ``done`` updates in all. Its decay warms
    up as (1 + done) / (10 + done), so the first updates are not averaged with the random
    initial weights."""
    rate = 1.0 - min(decay, (1.0 + done) / (10.0 + done))
    with torch.no_grad():
        for mean, value in zip(average.parameters(), model.parameters(), strict=True):
            mean.lerp_(value, rate)


def train_round(
    policy: Policy,
    obs: torch.Tensor,
    labels: torch.Tensor,
    stats: Statistics,
    config,
    seed,
    midway=None,
    average: torch.nn.Module | None = None,
    done: int = 0,
) -> float:
    """``updates_per_round`` Adam steps of the distillation loss on random batches of the
    aggregate (standardised observations), on the policy's device (the batches are drawn on
    the CPU, so every device trains on the same batches); returns the mean loss of the last
    tenth. ``midway(updates)``, where given, is called after each 1/K of the updates but the
    last (K = ``config.evaluations_per_round``). ``average``, where given, follows the weights
    with decay ``config.average_decay`` (``done``: the updates of the rounds before)."""
    actor, device = policy.actor, policy.device
    actor.train()
    generator = torch.Generator().manual_seed(seed)
    optimizer = torch.optim.Adam(actor.parameters(), lr=config.lr)
    steps = config.updates_per_round

    def decay(update: int) -> float:
        cosine = 0.5 * (1 + math.cos(math.pi * update / steps))
        return FINAL_LR_FRACTION + (1 - FINAL_LR_FRACTION) * cosine

    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, decay)
    standard = ((obs - stats.obs_mean) / stats.obs_std).to(device)
    joints = torch.from_numpy(joint_columns(policy.layout, config.noised_joints)).to(device)
    labels, weights = labels.to(device), stats.target_weights.to(device)
    pedal_down = (labels[:, -1] > 0).float()
    stops = {
        k * steps // config.evaluations_per_round for k in range(1, config.evaluations_per_round)
    }
    losses = []
    for update in range(1, steps + 1):
        batch = torch.randint(len(obs), (config.batch_size,), generator=generator).to(device)
        inputs = standard[batch]
        if config.joint_noise > 0:
            noise = torch.randn((config.batch_size, len(joints)), generator=generator)
            inputs[:, joints] += config.joint_noise * noise.to(device)
        mean, _ = actor(inputs)
        if config.residual_scale:  # corrections, the pedal's too (the plan's pedal is right)
            loss = (torch.tanh(mean) - labels[batch]).square().mean()
        else:
            error = (torch.tanh(mean[:, :-1]) - labels[batch, :-1]).square()
            regression = (error * weights).mean()
            pedal = F.binary_cross_entropy_with_logits(mean[:, -1], pedal_down[batch])
            loss = regression + pedal
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        if average is not None:
            average_into(average, actor, config.average_decay, done + update - 1)
        losses.append(loss.item())
        if midway is not None and update in stops:
            midway(update)
    actor.eval()
    return float(np.mean(losses[-max(1, steps // 10) :]))


def evaluate(env, policy: Policy) -> dict:
    """The deterministic student's key and pedal P/R/F1 on one episode (seed 0)."""
    from piano_eval.episodes import play_episode
    from piano_policy.network_player import NetworkPlayer

    return play_episode(env, NetworkPlayer(policy, env), seed=0).scores()


def mean_scores(scores: list[dict]) -> dict:
    """Each score's mean over episodes; a pedal score only over the pieces that have one
    (None where none has)."""
    means = {}
    for name in SCORE_NAMES:
        values = [s[name] for s in scores if s[name] is not None]
        means[name] = float(np.mean(values)) if values else None
    return means


def pieces_of(piece: str) -> list[str]:
    """The pieces a run trains on: ``piece`` itself, or the MIDI files that the pieces.json of
    the directory ``piece`` lists (as ``ros2 run piano_score pieces`` writes them)."""
    directory = Path(piece)
    if not directory.is_dir():
        return [piece]
    listing = directory / MANIFEST
    try:
        entries = json.loads(listing.read_text())["pieces"]
        files = [str(directory / entry["file"]) for entry in entries]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ConfigError(f"{directory} is not a folder of pieces ({listing}: {error})") from None
    if not files:
        raise ConfigError(f"{listing} lists no pieces")
    return files


def evaluation_subset(pieces: list[str], count: int) -> list[str]:
    """``count`` of ``pieces`` spread evenly over the list (all of them when fewer)."""
    if len(pieces) <= count:
        return list(pieces)
    return [pieces[i * len(pieces) // count] for i in range(count)]


class Distiller:
    """A distillation run in ``out``: rounds, their data, checkpoints and metrics.

    Args:
        config: the run's settings.
        out: its directory.
        resume: continue after the last finished round of a run already there.
        device: where the student trains (``auto``: CUDA when there is one); it plays on the
            CPU, as the policy node runs it.

    Raises:
        ConfigError: a run is already in ``out`` (without resume), or another config's.
        EnvSpecError: the piece or an env option cannot make the env.
    """

    def __init__(
        self, config: DistillConfig, out: str | Path, resume: bool = False, device: str = "cpu"
    ):
        self.config, self.out = config, Path(out)
        self.state_path = self.out / "state.pt"
        if self.state_path.exists() and not resume:  # refused before any teacher searches
            raise ConfigError(f"{self.out} already holds a run: pass --resume or a new --out")
        self.pieces = pieces_of(config.piece)
        self.evaluation = evaluation_subset(self.pieces, config.evaluation_pieces)
        self._kept: dict[str, tuple] = {}  # the evaluation pieces' envs, built once
        self.layout = self._piece(self.evaluation[0])[0].layout
        self.policy = Policy.fresh(
            self.layout, config.network, config.seed, device=resolve_device(device)
        )
        if config.residual_scale:  # starts as the plan, bit for bit
            zero_correction(self.policy.actor)
            self.policy.residual = Residual(config.residual_scale)
        # the weights' moving average: the student that plays, where the run keeps one
        self.average = copy.deepcopy(self.policy.actor) if config.average_decay > 0 else None
        self.stats: Statistics | None = None
        self.next_round, self.best_f1 = 0, -1.0
        self._best: Policy | None = None  # the best student of the round being played
        if self.state_path.exists():
            self._load_state()
        self.data = [self._load_round(r) for r in range(self.next_round)]

    def _piece(self, piece: str) -> tuple:
        """The wrapped env of ``piece`` and its teacher (an evaluation piece's are kept)."""
        found = self._kept.get(piece)
        if found is None:
            config = self.config
            wrapped = make_env(PIANO, piece, parse_options(config.env_options), config.seed)
            offsets_file = self.out / "teachers" / f"{Path(piece).name}.npy"
            teacher = Teacher(
                wrapped.unwrapped,
                config.teacher,
                config.residual_scale,
                offsets_file,
                config.search_config(),
            )
            found = (wrapped, teacher)
            if piece in self.evaluation:
                self._kept[piece] = found
        return found

    def piece_of(self, round_index: int, episode: int) -> str:
        """The piece an episode plays: a generalist's pieces in a seeded order, in turn."""
        order = np.random.default_rng(round_seed(self.config.seed, 0, 2)).permutation(
            len(self.pieces)
        )
        turn = round_index * self.config.episodes_per_round + episode
        return self.pieces[order[turn % len(self.pieces)]]

    def run(self, progress: bool = True) -> list[dict]:
        """Plays the remaining rounds; returns all rounds' metrics rows."""
        total = self.config.rounds
        with tqdm(
            total=total,
            initial=self.next_round,
            desc="distill",
            unit="round",
            disable=not progress,
        ) as bar:
            while self.next_round < total:
                row = self.play_round(self.next_round)
                bar.set_postfix(key_f1=f"{row['key_f1']:.3f}", labels=row["labels"])
                bar.update()
        return self.metrics()

    def play_round(self, index: int) -> dict:
        """Records, aggregates, trains, evaluates and saves one round; its metrics row."""
        config = self.config
        started, cpu = time.perf_counter(), time.process_time()
        rng = np.random.default_rng(round_seed(config.seed, index, 0))
        student = None if index == 0 else self._student()
        beta = config.beta_of(index)
        recorded, skipped = [], 0
        for episode in range(config.episodes_per_round):
            wrapped, teacher = self._piece(self.piece_of(index, episode))
            noise = config.noise_of(episode)
            recorded.append(record_episode(wrapped.unwrapped, teacher, student, noise, beta, rng))
            skipped += teacher.skipped_notes
        obs = np.concatenate([o for o, _ in recorded])
        labels = np.concatenate([a for _, a in recorded])
        self._save_round(index, obs, labels)
        self.data.append((obs, labels))
        if self.stats is None:
            lengths = [len(a) for _, a in recorded]
            self.stats = Statistics.of(self.layout, obs, labels, config.target_weighting, lengths)
        collected = time.perf_counter()
        all_obs = torch.from_numpy(np.concatenate([o for o, _ in self.data]))
        all_labels = torch.from_numpy(np.concatenate([a for _, a in self.data]))
        evaluations, self._best = [], None
        loss = train_round(
            self.policy,
            all_obs,
            all_labels,
            self.stats,
            config,
            round_seed(config.seed, index, 1),
            midway=lambda updates: evaluations.append(self._evaluate(index, updates)[1]),
            average=self.average,
            done=index * config.updates_per_round,
        )
        trained = time.perf_counter()
        student, scores = self._evaluate(index, config.updates_per_round)
        evaluations.append(scores)
        evaluated = time.perf_counter()
        student.save(self.out / "rounds" / f"round_{index:02d}.pt")
        if self._best is not None:  # written with the round, so a stopped round leaves none
            self._best.save(self.out / "best.pt")
        row = {
            "round": index,
            "labels": len(all_obs),
            "new_labels": len(obs),
            "beta": beta,
            "skipped_notes": skipped,
            "loss": loss,
            **{name: scores[name] for name in SCORE_NAMES},
            "collect_s": collected - started,
            "train_s": trained - collected,
            "eval_s": evaluated - trained,
            "cpu_s": time.process_time() - cpu + self._previous_cpu(),
        }
        self._append_rows("metrics.csv", METRICS, row["round"], [row])
        self._append_rows("evaluations.csv", EVALUATIONS, index, evaluations)
        self.next_round = index + 1
        self._save_state()
        return row

    def _student(self) -> Policy:
        """The student as it plays now (the weights' average where the run keeps one), on the
        CPU, reading raw observations."""
        policy = self.policy
        if self.average is not None:
            policy = Policy(policy.layout, policy.network, self.average, policy.residual)
        return folded_policy(policy, self.stats)

    def _evaluate(self, index: int, updates: int) -> tuple[Policy, dict]:
        """The student as it is now, and its scores (with the round and updates); kept as the
        round's candidate for ``best.pt`` when its key F1 is the best so far."""
        student = self._student()
        scores = mean_scores(
            [evaluate(self._piece(piece)[0].unwrapped, student) for piece in self.evaluation]
        )
        if scores["key_f1"] > self.best_f1:
            self.best_f1, self._best = scores["key_f1"], student
        return student, {"round": index, "updates": updates, **scores}

    def metrics(self, name: str = "metrics.csv") -> list[dict]:
        """The rows of ``metrics.csv`` (or ``evaluations.csv``) of the finished rounds."""
        path = self.out / name
        if not path.exists():
            return []
        with path.open(newline="") as file:
            rows = [dict(row) for row in csv.DictReader(file)]
        return [row for row in rows if int(row["round"]) < self.next_round]

    def _previous_cpu(self) -> float:
        rows = self.metrics()
        return float(rows[-1]["cpu_s"]) if rows else 0.0

    def _append_rows(self, name: str, fields: tuple, index: int, new: list[dict]) -> None:
        # Rows of a round that did not finish (a run killed before saving its state) go.
        kept = [r for r in self.metrics(name) if int(r["round"]) < index]
        rows = [*kept, *({k: ("" if v is None else v) for k, v in r.items()} for r in new)]

        def write(file):
            file.write(_csv_text(rows, fields).encode())

        checkpoint.atomic_write(self.out / name, write)

    def _save_round(self, index: int, obs: np.ndarray, labels: np.ndarray) -> None:
        path = self.out / "data" / f"round_{index:02d}.npz"
        checkpoint.atomic_write(path, lambda file: np.savez(file, obs=obs, labels=labels))

    def _load_round(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        path = self.out / "data" / f"round_{index:02d}.npz"
        try:
            with np.load(path) as data:
                return data["obs"], data["labels"]
        except (OSError, KeyError, ValueError) as error:
            raise ConfigError(f"cannot resume: the labels of round {index} ({path}): {error}")

    def _save_state(self) -> None:
        state = {
            "format": STATE_FORMAT,
            "config": to_dict(self.config),
            "pieces": self.pieces,
            "next_round": self.next_round,
            "best_f1": self.best_f1,
            "actor": self.policy.actor.state_dict(),
            "stats": self.stats.to_dict(),
        }
        if self.average is not None:
            state["average"] = self.average.state_dict()
        checkpoint.atomic_torch_save(self.state_path, state)

    def _load_state(self) -> None:
        try:
            state = torch.load(self.state_path, map_location="cpu", weights_only=True)
        except Exception as error:  # torch raises many types for damaged files
            raise ConfigError(f"cannot resume from {self.state_path}: {error}") from None
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ConfigError(f"{self.state_path} is not a distillation state")
        saved = from_dict(DistillConfig, state["config"])
        if dataclasses.replace(saved, rounds=self.config.rounds) != self.config:
            differences = ", ".join(
                f"{f.name}={getattr(saved, f.name)!r} (now {getattr(self.config, f.name)!r})"
                for f in dataclasses.fields(DistillConfig)
                if f.name != "rounds" and getattr(saved, f.name) != getattr(self.config, f.name)
            )
            raise ConfigError(f"cannot resume a run of other settings: {differences}")
        if state.get("pieces", self.pieces) != self.pieces:
            raise ConfigError(f"cannot resume: the pieces in {self.config.piece} have changed")
        self.policy.actor.load_state_dict(state["actor"])
        if self.average is not None:
            self.average.load_state_dict(state["average"])
        self.stats = Statistics(**state["stats"])
        self.next_round, self.best_f1 = state["next_round"], state["best_f1"]


def _csv_text(rows: list[dict], fields: tuple) -> str:
    import io

    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return text.getvalue()


def parse_args(argv=None) -> tuple[DistillConfig, Path, bool, str]:
    """The run's config, directory, resume flag and device from the command line."""
    defaults = DistillConfig()
    parser = argparse.ArgumentParser(prog="distill", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--piece",
        default=defaults.piece,
        help="a piece, or a folder written by `ros2 run piano_score pieces` (a generalist)",
    )
    parser.add_argument(
        "--encoder",
        default=defaults.network.encoder,
        choices=("mlp", "rnn", "gru", "lstm", "attention"),
    )
    for name in (*COUNTS, "seed"):
        parser.add_argument(
            "--" + name.replace("_", "-"), type=int, default=getattr(defaults, name)
        )
    parser.add_argument("--noise", type=float, nargs="+", default=list(defaults.noise))
    parser.add_argument("--beta", type=float, default=defaults.beta)
    parser.add_argument("--lr", type=float, default=defaults.lr)
    parser.add_argument(
        "--joint-noise",
        type=float,
        default=defaults.joint_noise,
        help="std of the noise on the standardised joint positions while training (0: none)",
    )
    parser.add_argument(
        "--noised-joints",
        choices=NOISED_JOINTS,
        default=defaults.noised_joints,
        help="the joints --joint-noise is added to",
    )
    parser.add_argument(
        "--average-decay",
        type=float,
        default=defaults.average_decay,
        help="play, score and save a moving average of the weights (e.g. 0.999; 0: off)",
    )
    parser.add_argument(
        "--target-weighting",
        choices=WEIGHTINGS,
        default=None,
        help="default: std, and none for a residual student",
    )
    parser.add_argument("--teacher", choices=("plan", "search"), default=defaults.teacher)
    parser.add_argument(
        "--search-setting",
        nargs="+",
        default=[],
        metavar="NAME=VALUE",
        help="the search teacher's SearchConfig (e.g. robust_rollouts=2 robust_noise=0.002)",
    )
    parser.add_argument(
        "--residual-scale",
        type=float,
        default=defaults.residual_scale,
        help="> 0: the student is a residual player over the expert's plan (e.g. 0.1)",
    )
    parser.add_argument("--env-options", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", type=Path, required=True, help="the run's directory")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out")
    parser.add_argument(
        "--device", choices=DEVICES, default="auto", help="where the student trains"
    )
    args = parser.parse_args(argv)
    config = DistillConfig(
        piece=args.piece,
        network=NetworkConfig(encoder=args.encoder),
        evaluation_pieces=args.evaluation_pieces,
        evaluations_per_round=args.evaluations_per_round,
        rounds=args.rounds,
        episodes_per_round=args.episodes_per_round,
        noise=tuple(args.noise),
        beta=args.beta,
        updates_per_round=args.updates_per_round,
        batch_size=args.batch_size,
        lr=args.lr,
        joint_noise=args.joint_noise,
        noised_joints=args.noised_joints,
        average_decay=args.average_decay,
        target_weighting=args.target_weighting or ("none" if args.residual_scale else "std"),
        teacher=args.teacher,
        search_settings=tuple(args.search_setting),
        residual_scale=args.residual_scale,
        env_options=tuple(args.env_options),
        seed=args.seed,
    )
    return config, args.out, args.resume, args.device


def main(argv=None) -> int:
    """Entry point of ``distill``: parses flags, distils, returns the exit status."""
    torch.set_num_threads(1)
    try:
        config, out, resume, device = parse_args(argv)
        distiller = Distiller(config, out, resume, device)
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(to_dict(config), indent=2) + "\n")
        distiller.run()
    except (ConfigError, EnvSpecError, checkpoint.CheckpointError, OSError) as error:
        print(f"distill: error: {error}", file=sys.stderr)
        return 2
    # best.pt is the first of the best evaluations, mid-round ones included
    best = max(distiller.metrics("evaluations.csv"), key=lambda row: float(row["key_f1"]))
    print(
        f"distill: best: round {best['round']} after {best['updates']} updates: "
        f"key F1 {float(best['key_f1']):.3f} "
        f"(P {float(best['key_precision']):.3f}, R {float(best['key_recall']):.3f}); "
        f"{out / 'best.pt'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

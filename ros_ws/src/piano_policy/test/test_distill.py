"""DAgger distillation of the expert: labels, aggregation, checkpoints and resume, on Twinkle."""

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from piano_eval.episodes import play_episode
from piano_expert.expert import Expert
from piano_policy.config import ConfigError
from piano_policy.distill import (
    DistillConfig,
    Distiller,
    Statistics,
    Teacher,
    average_into,
    folded_policy,
    joint_columns,
    main,
    pieces_of,
    record_episode,
    to_canonical,
    train_round,
)
from piano_policy.envs import PIANO, make_env
from piano_policy.policy import Policy
from piano_policy.residual import (
    ExpertBase,
    Residual,
    corrected_command,
    zero_correction,
)
from piano_score.etudes import etude
from piano_score.music import load_score
from piano_score.notes import Note
from piano_score.pieces_cli import Entry, write_pieces
from piano_score.score import Score

torch.set_num_threads(1)

PIECE = "twinkle"
TIMING = ("collect_s", "train_s", "eval_s", "cpu_s")


class WatchedTeacher(Teacher):
    """The real teacher, noting the joint positions of every state it is asked about."""

    def __init__(self, env, kind, residual_scale=0.0):
        super().__init__(env, kind, residual_scale)
        self.asked = []

    def command(self, step):
        self.asked.append((step, self.env.physics.joint_positions.copy()))
        return super().command(step)


@pytest.fixture(scope="module")
def wrapped_env():
    return make_env(PIANO, PIECE, {}, seed=0)


def tiny_config(small_network, encoder="rnn", **changes) -> DistillConfig:
    values = dict(
        piece=PIECE,
        network=small_network(encoder),
        rounds=2,
        episodes_per_round=1,
        updates_per_round=20,
        batch_size=32,
    )
    return DistillConfig(**{**values, **changes})


def test_labels_are_the_clean_teacher_commands_at_the_states_the_student_visits(
    wrapped_env, small_network
):
    env = wrapped_env.unwrapped
    teacher = WatchedTeacher(env, "plan")
    student = Policy.fresh(wrapped_env.layout, small_network("rnn"), seed=1)
    rng = np.random.default_rng(0)
    obs, labels = record_episode(env, teacher, student, noise=0.05, beta=0.5, rng=rng)
    assert len(obs) == len(labels) == env.num_steps == len(teacher.asked)
    # An expert of its own, asked afresh at each visited state, gives the same labels.
    expert = Expert(load_score(PIECE).trajectory(), env.physics)
    rh = wrapped_env.layout.slices["rh_shadow_hand/joints_pos"]
    for (step, joints), observation, label in zip(teacher.asked, obs, labels, strict=True):
        expected = to_canonical(expert.act(step, joints), env.physics.ctrl_range)
        assert np.array_equal(label, expected.astype(np.float32))
        assert np.array_equal(observation[rh], joints[: rh.stop - rh.start].astype(np.float32))
    # The student (and the noise) steered: these are not the teacher's own states.
    clean_obs, clean_labels = record_episode(env, teacher, None, noise=0.0, beta=1.0, rng=rng)
    assert not np.array_equal(obs, clean_obs)
    assert np.abs(clean_labels).max() <= 1.0


def test_a_residual_student_learns_the_teacher_s_correction_of_the_plan(
    wrapped_env, small_network
):
    env = wrapped_env.unwrapped
    teacher = WatchedTeacher(env, "plan", residual_scale=0.5)
    trajectory = env.task.trajectory
    offsets = np.zeros((len(trajectory) + 1, 2))
    offsets[20:60, 0] = 0.02  # the right forearm 2 cm along, as a search might move it
    teacher.base = ExpertBase(trajectory, env.physics, offsets)
    student = Policy.fresh(wrapped_env.layout, small_network("rnn"), seed=1)
    zero_correction(student.actor)
    student.residual = Residual(0.5)
    obs, labels = record_episode(env, teacher, student, 0.0, 0.5, np.random.default_rng(0))
    assert len(labels) == env.num_steps == len(teacher.asked)
    plan, shifted = Expert(trajectory, env.physics), Expert(trajectory, env.physics)
    shifted.shift_forearms(offsets)
    ctrl_range = env.physics.ctrl_range
    clipped = 0
    for (step, joints), label in zip(teacher.asked, labels, strict=True):
        # the plan corrected by the label is the teacher's command at the state visited, where
        # the correction is within the scale (the IK's other forearm moves fingers a lot)
        corrected = corrected_command(plan.act(step, joints), label, 0.5, ctrl_range)
        wanted = np.clip(shifted.act(step, joints), ctrl_range[:, 0], ctrl_range[:, 1])
        within = np.abs(label) < 1
        np.testing.assert_allclose(corrected[within], wanted[within], atol=1e-6)
        clipped += (~within).sum()
    assert clipped < 0.01 * labels.size
    right_tx = list(env.physics.actuator_names).index("rh_forearm_tx")
    assert np.array_equal(labels[:20], np.zeros_like(labels[:20]))  # the plan's own steps
    assert labels[25:55, right_tx].min() > 0.06  # 2 cm is 0.066 of 0.5 half-ranges


def test_a_search_teacher_reads_its_kept_offsets_and_refuses_damaged_ones(wrapped_env, tmp_path):
    env = wrapped_env.unwrapped
    trajectory = env.task.trajectory
    offsets = np.zeros((len(trajectory) + 1, 2))
    offsets[30:50] = 0.01
    kept = tmp_path / "teachers" / "twinkle.npy"
    kept.parent.mkdir()
    np.save(kept, offsets)
    teacher = Teacher(env, "search", offsets_file=kept)  # read, not searched again
    env.reset(seed=0)
    joints = env.physics.joint_positions
    expected = ExpertBase(trajectory, env.physics, offsets).command(40, joints)
    assert np.array_equal(teacher.command(40), expected)
    assert not np.array_equal(expected, ExpertBase(trajectory, env.physics).command(40, joints))
    kept.write_bytes(b"not an array")
    with pytest.raises(ConfigError, match="holds no forearm offsets"):
        Teacher(env, "search", offsets_file=kept)
    np.save(kept, offsets[:-5])
    with pytest.raises(ConfigError, match="its own piece"):
        Teacher(env, "search", offsets_file=kept)


def test_a_residual_student_of_the_plan_plays_the_plan(wrapped_env, small_network, tmp_path):
    config = tiny_config(small_network, residual_scale=0.1, target_weighting="none")
    rows = Distiller(config, tmp_path / "run").run(progress=False)
    env = wrapped_env.unwrapped
    expert = Expert(env.task.trajectory, env.physics)
    expected = play_episode(env, expert, seed=0).scores()["key_f1"]
    assert [float(r["key_f1"]) for r in rows] == [expected, expected]  # its corrections are 0
    best = Policy.from_checkpoint(tmp_path / "run" / "best.pt")
    assert best.residual.scale == 0.1 and best.residual.forearm_offsets is None


@pytest.mark.parametrize("encoder", ["mlp", "rnn"])
def test_the_folded_policy_reads_raw_observations_as_the_trained_one_standardised(
    wrapped_env, small_network, encoder
):
    env = wrapped_env.unwrapped
    teacher = Teacher(env, "plan")
    obs, labels = record_episode(env, teacher, None, 0.1, 1.0, np.random.default_rng(0))
    stats = Statistics.of(wrapped_env.layout, obs, labels, "std")
    policy = Policy.fresh(wrapped_env.layout, small_network(encoder), seed=2)
    standard = ((torch.from_numpy(obs) - stats.obs_mean) / stats.obs_std).numpy()
    expected = policy.act(standard)
    folded = folded_policy(policy, stats)
    np.testing.assert_allclose(folded.act(obs), expected, atol=2e-5)
    assert not np.allclose(policy.act(obs), expected, atol=1e-3)  # the folding mattered
    assert stats.target_weights.mean().item() == pytest.approx(1.0)


def test_the_episode_weighting_ignores_the_spread_between_episodes(wrapped_env):
    # two pieces far apart on the keyboard: command 0 moves 0.1 within each, 1.0 between them
    rng = np.random.default_rng(0)
    labels = 0.1 * rng.standard_normal((200, 45))
    labels[100:, 0] += 1.0
    obs = rng.random((200, wrapped_env.layout.size), np.float32)
    spread = Statistics.of(wrapped_env.layout, obs, labels, "std").target_weights
    within = Statistics.of(wrapped_env.layout, obs, labels, "episode", [100, 100])
    assert spread[0].item() < 0.1 * spread[1:].mean().item()
    weights = within.target_weights
    assert weights[0].item() == pytest.approx(weights[1:].mean().item(), rel=0.3)
    single = Statistics.of(wrapped_env.layout, obs, labels, "episode")  # one episode: as std
    torch.testing.assert_close(single.target_weights, spread)


def test_joint_noise_teaches_the_student_to_read_the_goal_rather_than_its_pose(
    wrapped_env, small_network
):
    env, layout = wrapped_env.unwrapped, wrapped_env.layout
    obs, labels = record_episode(
        env, Teacher(env, "plan"), None, 0.1, 1.0, np.random.default_rng(0)
    )
    stats = Statistics.of(layout, obs, labels, "std")
    joints = joint_columns(layout)
    moved = obs.copy()
    moved[:, joints] += stats.obs_std[joints].numpy()  # every joint one std away
    change = {}
    for noise in (0.0, 10.0):
        config = tiny_config(small_network, "mlp", updates_per_round=300, joint_noise=noise)
        policy = Policy.fresh(layout, config.network, seed=0)
        train_round(policy, torch.from_numpy(obs), torch.from_numpy(labels), stats, config, 0)
        student = folded_policy(policy, stats)
        change[noise] = np.abs(student.act(moved) - student.act(obs)).mean()
    assert change[10.0] < 0.5 * change[0.0]


def test_the_forearm_columns_hold_the_forearm_slides(wrapped_env):
    from piano_sim.hands import joint_names

    env, layout = wrapped_env.unwrapped, wrapped_env.layout
    teacher = Teacher(env, "plan")
    env.reset(seed=0)
    for step in range(20):  # away from the all-zero initial pose
        result = env.step_command(teacher.command(step))[0]
    observation = env.flatten(result)
    positions = dict(zip(joint_names(), env.physics.joint_positions, strict=True))
    forearm = joint_columns(layout, "forearm")
    assert len(forearm) == 4 and set(forearm) < set(joint_columns(layout))
    slides = {v for k, v in positions.items() if "forearm" in k}
    assert len(slides) == 4 and {np.float32(v) for v in slides} == set(observation[forearm])


def test_a_run_aggregates_its_rounds_and_saves_policy_checkpoints(
    wrapped_env, small_network, tmp_path
):
    config = tiny_config(small_network)
    rows = Distiller(config, tmp_path / "run").run(progress=False)
    steps = wrapped_env.unwrapped.num_steps
    assert [int(r["round"]) for r in rows] == [0, 1]
    assert [int(r["labels"]) for r in rows] == [steps, 2 * steps]
    assert [float(r["beta"]) for r in rows] == [1.0, config.beta]
    for row in rows:
        assert 0.0 <= float(row["key_f1"]) <= 1.0 and row["sustain_f1"] == ""  # no pedal
    best = max(rows, key=lambda r: float(r["key_f1"]))
    for name in ("rounds/round_00.pt", "rounds/round_01.pt", "best.pt"):
        policy = Policy.from_checkpoint(
            tmp_path / "run" / name, layout=wrapped_env.layout, network=config.network
        )
        assert policy.action_dim == 45
    best_policy = Policy.from_checkpoint(tmp_path / "run" / "best.pt")
    round_policy = Policy.from_checkpoint(
        tmp_path / "run" / f"rounds/round_{best['round']:0>2}.pt"
    )
    probe = np.random.default_rng(0).random((3, wrapped_env.layout.size), np.float32)
    assert np.array_equal(best_policy.act(probe), round_policy.act(probe))


def test_evaluations_within_a_round_are_logged_and_the_best_of_all_is_kept(
    wrapped_env, small_network, tmp_path
):
    config = tiny_config(small_network, "mlp", evaluations_per_round=4)
    distiller = Distiller(config, tmp_path / "run")
    rows = distiller.run(progress=False)
    evaluations = distiller.metrics("evaluations.csv")
    assert [(int(e["round"]), int(e["updates"])) for e in evaluations] == [
        (r, u) for r in (0, 1) for u in (5, 10, 15, 20)
    ]
    for row in rows:  # a round's row is its last evaluation
        last = [e for e in evaluations if e["round"] == row["round"]][-1]
        assert last["key_f1"] == row["key_f1"]
    best = max(float(e["key_f1"]) for e in evaluations)
    env = wrapped_env.unwrapped
    from piano_policy.distill import evaluate

    assert evaluate(env, Policy.from_checkpoint(tmp_path / "run" / "best.pt"))["key_f1"] == best


@pytest.mark.parametrize("average_decay", [0.0, 0.9])
def test_a_resumed_run_ends_as_the_uninterrupted_one(small_network, tmp_path, average_decay):
    config = tiny_config(small_network, "mlp", average_decay=average_decay)
    whole = Distiller(config, tmp_path / "whole").run(progress=False)
    first = Distiller(dataclasses.replace(config, rounds=1), tmp_path / "split")
    assert len(first.run(progress=False)) == 1
    with pytest.raises(ValueError, match="pass --resume"):
        Distiller(config, tmp_path / "split")
    with pytest.raises(ValueError, match="lr=0.001 \\(now 0.002\\)"):
        Distiller(dataclasses.replace(config, lr=2e-3), tmp_path / "split", resume=True)
    resumed = Distiller(config, tmp_path / "split", resume=True).run(progress=False)
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMING} for r in rows]  # noqa: E731
    assert strip(resumed) == strip(whole)
    for name in ("rounds/round_01.pt", "best.pt"):
        probe = np.random.default_rng(1).random((4, 1130), np.float32)
        a = Policy.from_checkpoint(tmp_path / "whole" / name).act(probe)
        b = Policy.from_checkpoint(tmp_path / "split" / name).act(probe)
        assert np.array_equal(a, b)
    with np.load(tmp_path / "split" / "data" / "round_01.npz") as data:
        assert data["obs"].shape == (161, 1130) and data["labels"].shape == (161, 45)


def test_the_weights_average_is_the_student_that_plays_and_is_saved(small_network, tmp_path):
    mean, value = torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)
    before = mean.weight.detach().clone()
    average_into(mean, value, decay=0.5, done=1000)
    torch.testing.assert_close(mean.weight, (before + value.weight) / 2)
    average_into(mean, value, decay=0.99, done=0)  # warming up: decay (1 + 0) / (10 + 0)
    torch.testing.assert_close(mean.weight, 0.1 * (before + value.weight) / 2 + 0.9 * value.weight)

    config = tiny_config(small_network, "mlp", rounds=1, average_decay=0.9)
    distiller = Distiller(config, tmp_path / "run")
    distiller.run(progress=False)
    probe = np.random.default_rng(2).random((4, 1130), np.float32)
    saved = Policy.from_checkpoint(tmp_path / "run" / "rounds" / "round_00.pt").act(probe)
    average = Policy(distiller.layout, config.network, distiller.average)
    trained = folded_policy(distiller.policy, distiller.stats).act(probe)
    assert np.array_equal(saved, folded_policy(average, distiller.stats).act(probe))
    assert not np.allclose(saved, trained, atol=1e-4)


def test_the_command_line_names_the_best_evaluation_that_best_pt_holds(tmp_path, capsys):
    out = tmp_path / "run"
    settings = ["--rounds", "1", "--episodes-per-round", "1", "--updates-per-round", "20"]
    assert main([*settings, "--evaluations-per-round", "2", "--out", str(out)]) == 0
    with (out / "evaluations.csv").open(newline="") as file:
        rows = list(csv.DictReader(file))
    assert [int(r["updates"]) for r in rows] == [10, 20]
    best = max(rows, key=lambda r: float(r["key_f1"]))
    printed = capsys.readouterr().out.strip().splitlines()[-1]
    assert printed.startswith(
        f"distill: best: round 0 after {best['updates']} updates: "
        f"key F1 {float(best['key_f1']):.3f}"
    )


def test_the_command_line_refuses_bad_settings_in_one_line(tmp_path, capsys):
    for bad, reason in (
        (["--rounds", "0"], "rounds must be >= 1, got 0"),
        (["--piece", "no_such_piece"], "no_such_piece"),
        (["--noise", "-0.1"], "noise needs one or more scales >= 0"),
        (["--average-decay", "1"], "average_decay must be in [0, 1), got 1.0"),
        (["--residual-scale", "3"], "the residual scale must be in (0, 2], got 3.0"),
        (
            ["--residual-scale", "0.1", "--target-weighting", "std"],
            "weigh them alike (target_weighting none)",
        ),
        (["--search-setting", "samples=4"], "use teacher search"),
        (["--teacher", "search", "--search-setting", "sample=4"], "'sample=4' is not NAME=VALUE"),
        *(
            [(["--device", "cuda"], "torch sees no CUDA device")]
            if not torch.cuda.is_available()
            else []
        ),
    ):
        assert main([*bad, "--out", str(tmp_path / "run")]) == 2
        error = capsys.readouterr().err
        assert error.startswith("distill: error: ") and reason in error
        assert len(error.strip().splitlines()) == 1
    assert not (tmp_path / "run" / "state.pt").exists()


def test_a_generalist_run_plays_every_piece_of_a_folder_and_counts_the_notes_skipped(
    small_network, tmp_path
):
    # a right-hand cluster of seven keys: the planner fingers five of them
    cluster = Score(tuple(Note(60 + i, 0.5, 1.5, 80, "right") for i in range(7)), name="cluster")
    pieces = [etude("scale", 3), cluster, etude("melody", 4)]
    write_pieces([Entry(score, "etude") for score in pieces], [], tmp_path / "pieces")
    config = tiny_config(
        small_network,
        "mlp",
        piece=str(tmp_path / "pieces"),
        rounds=1,
        episodes_per_round=3,
        evaluation_pieces=2,
    )
    distiller = Distiller(config, tmp_path / "run")
    played = [distiller.piece_of(0, episode) for episode in range(3)]
    assert sorted(Path(p).stem for p in played) == sorted(s.name for s in pieces)
    assert len(distiller.evaluation) == 2 and set(distiller.evaluation) < set(played)
    row = distiller.run(progress=False)[0]
    envs = {p: make_env(PIANO, p, {}, seed=0).unwrapped for p in played}
    assert int(row["labels"]) == sum(env.num_steps for env in envs.values())
    cluster_file = str(tmp_path / "pieces" / "cluster.mid")
    skipped = Teacher(envs[cluster_file], "plan").skipped_notes
    assert skipped == 2 and int(row["skipped_notes"]) == skipped
    assert 0.0 <= float(row["key_f1"]) <= 1.0


def test_a_folder_without_its_listing_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="is not a folder of pieces"):
        pieces_of(str(tmp_path / "empty"))
    assert pieces_of("twinkle") == ["twinkle"]

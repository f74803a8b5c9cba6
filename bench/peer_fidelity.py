"""Fidelity against the real RoboPianist 1.0.10: the same commands stepped in both envs.

RoboPianist 1.0.10 (the PyPI wheel) runs in a side venv, built on first use with the project's
MuJoCo and dm_control versions (pinned by constraints.txt); its audio modules are not installed.
The piece is exported to MIDI with piano_score's exporter and read by RoboPianist's own reader
(fingers, which RoboPianist cannot read from a MIDI file, are set on its notes by pitch and
onset). 200 seeded canonical actions are converted once to actuator units
(``piano_sim.actions.canonical_to_actuator``) and fed to both envs, no randomisation; an episode
that ends is reset in both.

Printed and written as JSON (maxima over all steps, absolute):
  joint_max_diff        hand and forearm joint positions
  key_steps_differing   steps where any key activation differs
  sustain_max_diff      the sustain state
  reward_max_diff       {term: value} for every reward term and the total
  obs_max_diff          the flat observation (float32, sorted keys), reset included
  obs_size              [project, RoboPianist] observation lengths
  goal_frames_equal     for every repertoire piece exported to MIDI and read by RoboPianist:
                        key frames and fingers equal to the project's trajectory
  sustain_frames_equal  the same for the sustain frames
  per_piece             each piece's comparison, and RoboPianist's count of pedal events read
  first_differing_step  first step with any joint difference (None if none)

Usage (not part of the test run: the first run installs the peer, ~1 min):
  python bench/peer_fidelity.py [--steps 200] [--piece twinkle] [--seed 0] --json OUT.json
  [--fingering none]  (the piece unfingered: RoboPianist's 1120 values and four terms)
  [--no-goals]        (skip the repertoire's goal frames)
  [--peer-venv DIR]   (default $XDG_CACHE_HOME/pianist/peer-robopianist-1.0.10)
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]
_SRC = _ROOT / "ros_ws" / "src"
for _package in ("piano_sim", "piano_score"):
    if (_SRC / _package).is_dir() and str(_SRC / _package) not in sys.path:
        sys.path.insert(0, str(_SRC / _package))

import numpy as np  # noqa: E402

from piano_score.midi import TEMPO, TICKS_PER_BEAT  # noqa: E402
from piano_score.music import export, load_score, repertoire  # noqa: E402
from piano_sim.actions import canonical_to_actuator  # noqa: E402
from piano_sim.env import make_env  # noqa: E402

PEER_RUNNER = Path(__file__).with_name("_robopianist_peer.py")
ROBOPIANIST = "robopianist==1.0.10"
# Installed without their dependencies: their audio and notebook dependencies are not needed.
PEER_NO_DEPS = (
    ROBOPIANIST, "note_seq==0.0.5", "dm_env_wrappers==0.0.13", "mujoco_utils==0.0.6",
    "pretty_midi==0.2.11.post0",
)  # fmt: skip
# Installed with their dependencies, pinned to the project's versions by constraints.txt.
PEER_DEPS = ("numpy", "scipy", "mujoco", "dm-control", "dm-env", "absl-py", "mido", "protobuf",
             "six", "importlib_resources")  # fmt: skip
TICKS_PER_SECOND = TICKS_PER_BEAT * 1_000_000 // TEMPO
# Our task options and RoboPianist's names for the same model and task.
PEER_OPTIONS = {
    "n_steps_lookahead": 10,
    "gravity_compensation": True,
    "primitive_fingertip_collisions": True,
    "reduced_action_space": False,
    "change_color_on_activation": False,
    "disable_colorization": True,
}
PROJECT_TERMS = {
    "key_press_reward": "key_press",
    "sustain_reward": "sustain",
    "energy_reward": "energy",
    "fingering_reward": "fingering",
    "forearm_reward": "forearm",
}


def default_peer_venv() -> Path:
    cache_home = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache_home) / "pianist" / "peer-robopianist-1.0.10"


def peer_python(venv: Path) -> Path:
    """The side venv's Python, building the venv first when RoboPianist does not import there."""
    python = venv / "bin" / "python"
    probe = [str(python), str(PEER_RUNNER), "--probe"]
    if python.exists() and subprocess.run(probe, capture_output=True).returncode == 0:
        return python
    print(f"building the RoboPianist side venv in {venv} ...", file=sys.stderr)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    pip = [str(python), "-m", "pip", "install", "-q"]
    subprocess.run(pip + ["-c", str(_ROOT / "constraints.txt"), *PEER_DEPS], check=True)
    subprocess.run(pip + ["--no-deps", *PEER_NO_DEPS], check=True)
    subprocess.run(probe, check=True)
    return python


def run_peer(python: Path, request: dict, workdir: Path) -> dict:
    """Runs the peer with ``request``; returns its arrays."""
    request_path, out = workdir / "request.json", workdir / f"{request['mode']}.npz"
    request_path.write_text(json.dumps(request))
    subprocess.run(
        [str(python), str(PEER_RUNNER), str(request_path), str(out)],
        check=True,
        env={**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "")},
    )
    with np.load(out) as arrays:
        return dict(arrays)


def fingers(score) -> list[list[int]]:
    """[pitch, onset tick, finger] of each fingered note, as the exported file places them.

    The fingers are those of the trajectory the env plays (``Score.trajectory``'s default
    "annotated" mode: the piece's own, the planner's for notes without one).
    """
    resolved = score.with_fingering("annotated").score
    return [
        [note.pitch, round(note.onset * TICKS_PER_SECOND), note.finger]
        for note in resolved.notes
        if note.finger >= 0
    ]


def play_project(env, commands: np.ndarray) -> dict:
    """Steps the project's env with the commands; the same records as the peer's."""
    physics = env.physics
    observation, _ = env.reset()
    records = {
        "reset_obs": env.flatten(observation),
        "reset_joints": physics.joint_positions.copy(),
    }
    steps = {k: [] for k in ("joints", "activation", "key_state", "sustain", "obs")}
    terms = {}
    done = False
    for command in commands:
        if done:
            env.reset()
        observation, reward, terminated, truncated, info = env.step_command(command)
        done = terminated or truncated
        steps["joints"].append(physics.joint_positions.copy())
        steps["activation"].append(physics.key_activation.copy())
        steps["key_state"].append(physics.key_state.copy())
        steps["sustain"].append(physics.sustain_state)
        steps["obs"].append(env.flatten(observation))
        for name, value in info["reward_terms"].items():
            terms.setdefault(name, []).append(value)
        terms.setdefault("total", []).append(reward)
    records.update({f"step_{k}": np.asarray(v) for k, v in steps.items()})
    records.update({f"reward_{k}": np.asarray(v) for k, v in terms.items()})
    return records


def max_diff(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape:
        return float("inf")
    return float(np.max(np.abs(a - b), initial=0.0))


def compare_play(ours: dict, peer: dict) -> dict:
    joint_diff = np.abs(ours["step_joints"] - peer["step_joints"]).max(axis=1)
    differing = np.flatnonzero(joint_diff > 0)
    reward = {}
    for peer_name, name in PROJECT_TERMS.items():
        if f"reward_{peer_name}" in peer or f"reward_{name}" in ours:
            reward[name] = max_diff(
                ours.get(f"reward_{name}", np.nan), peer.get(f"reward_{peer_name}", np.nan)
            )
    reward["total"] = max_diff(ours["reward_total"], peer["reward_total"])
    obs_ours = np.vstack([ours["reset_obs"], ours["step_obs"]]).astype(np.float32)
    obs_peer = np.vstack([peer["reset_obs"], peer["step_obs"]]).astype(np.float32)
    return {
        "joint_max_diff": float(joint_diff.max()),
        "key_steps_differing": int(
            (ours["step_activation"] != peer["step_activation"]).any(axis=1).sum()
        ),
        "key_state_max_diff": max_diff(ours["step_key_state"], peer["step_key_state"]),
        "sustain_max_diff": max_diff(ours["step_sustain"], peer["step_sustain"]),
        "reward_max_diff": reward,
        "obs_max_diff": max_diff(obs_ours, obs_peer),
        "obs_size": [int(obs_ours.shape[1]), int(obs_peer.shape[1])],
        "reset_joint_max_diff": max_diff(ours["reset_joints"], peer["reset_joints"]),
        "first_differing_step": int(differing[0]) if len(differing) else None,
        "joint_diff_at": {
            str(s): float(joint_diff[s])
            for s in (0, 3, 10, 100, len(joint_diff) - 1)
            if s < len(joint_diff)
        },
    }


def compare_goals(python: Path, workdir: Path, control_timestep: float) -> dict:
    pieces, trajectories = {}, {}
    for name in repertoire():
        score = load_score(name)
        path = workdir / f"{name}.mid"
        export(score, path)
        pieces[name] = {"midi": str(path), "fingers": fingers(score)}
        trajectories[name] = score.trajectory(control_timestep=control_timestep)
    peer = run_peer(
        python, {"mode": "goals", "pieces": pieces, "control_timestep": control_timestep}, workdir
    )
    per_piece = {}
    for name, trajectory in trajectories.items():
        keys, sustain, key_fingers = (peer[f"{name}/{k}"] for k in ("keys", "sustain", "fingers"))
        ours_fingers = trajectory.key_fingers
        if ours_fingers is None:
            ours_fingers = np.full(trajectory.keys.shape, -1, np.int8)
        peer_fingers = (
            np.where(keys, key_fingers, -1)
            if bool(peer[f"{name}/has_fingering"])
            else np.full(keys.shape, -1, np.int8)
        )
        ours_fingers = np.where(trajectory.keys, ours_fingers, -1)
        same_shape = keys.shape == trajectory.keys.shape
        per_piece[name] = {
            "frames": [len(trajectory), len(keys)],
            "keys_equal": bool(same_shape and (keys == trajectory.keys).all()),
            "fingers_equal": bool(same_shape and (peer_fingers == ours_fingers).all()),
            "sustain_equal": bool(
                sustain.shape == trajectory.sustain.shape and (sustain == trajectory.sustain).all()
            ),
            "peer_sustain_events": int(peer[f"{name}/sustain_events"]),
            "our_sustain_events": len(load_score(name).sustain),
        }
    return {
        "goal_frames_equal": all(
            p["keys_equal"] and p["fingers_equal"] for p in per_piece.values()
        ),
        "sustain_frames_equal": all(p["sustain_equal"] for p in per_piece.values()),
        "per_piece": per_piece,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--piece", default="twinkle")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--peer-venv", type=Path, default=default_peer_venv())
    parser.add_argument("--no-goals", action="store_true", help="skip the repertoire check")
    parser.add_argument(
        "--fingering",
        choices=("annotated", "none"),
        default="annotated",
        help="none: play the piece unfingered (RoboPianist: 1120 values, 4 terms)",
    )
    args = parser.parse_args(argv)

    python = peer_python(args.peer_venv)
    with tempfile.TemporaryDirectory(prefix="peer_fidelity_") as tmp:
        workdir = Path(tmp)
        score = load_score(args.piece)
        midi_path = workdir / "piece.mid"
        export(score, midi_path)
        trajectory = score.trajectory(control_timestep=0.05, fingering=args.fingering)
        env = make_env(trajectory, n_steps_lookahead=PEER_OPTIONS["n_steps_lookahead"])
        rng = np.random.default_rng(args.seed)
        actions = rng.uniform(-1.0, 1.0, (args.steps, env.action_space.shape[0]))
        commands = canonical_to_actuator(actions, env.physics.ctrl_range)
        np.save(workdir / "commands.npy", commands)
        ours = play_project(env, commands)
        peer = run_peer(
            python,
            {
                "mode": "play",
                "midi": str(midi_path),
                "fingers": fingers(score) if args.fingering == "annotated" else [],
                "commands": str(workdir / "commands.npy"),
                "options": PEER_OPTIONS,
            },
            workdir,
        )
        result = {
            "piece": args.piece,
            "steps": args.steps,
            "seed": args.seed,
            "fingering": args.fingering,
        }
        result.update(compare_play(ours, peer))
        model_diff = {}
        for key in (k for k in peer if k.startswith("model_")):
            field = key[len("model_") :]
            model_diff[field] = max_diff(getattr(env.physics.model, field), peer[key])
        result["model_max_diff"] = model_diff
        if not args.no_goals:
            result.update(compare_goals(python, workdir, 0.05))
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

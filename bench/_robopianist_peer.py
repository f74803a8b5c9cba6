"""The RoboPianist 1.0.10 side of bench/peer_fidelity.py; runs in the side venv's Python.

Usage: PEER_PYTHON _robopianist_peer.py REQUEST.json OUT.npz

REQUEST holds ``mode``:
  "play":  midi (path), fingers ([[pitch, onset_tick, finger], ...]), commands (path of an
           (N, A) float64 .npy in actuator units), options (PianoWithShadowHands kwargs).
           Steps RoboPianist's own environment with the commands, resetting when an episode
           ends, and records per step: hand joints, key activation, key state, sustain state,
           every reward term, the flat observation (sorted keys), and the compiled model's
           arrays (for diagnosing model differences).
  "goals": pieces ({name: {midi, fingers}}), control_timestep. Reads each MIDI with
           RoboPianist's reader and writes its NoteTrajectory frames: keys, sustain, fingers.

Only RoboPianist's task and music modules are imported; its audio and plotting dependencies
(pyaudio, fluidsynth, librosa, bokeh, ...) are stubbed, none of them runs.
"""

import json
import sys
import types


class _Stub(types.ModuleType):
    """A module whose every attribute is another stub (never called by the code we run)."""

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Stub(f"{self.__name__}.{name}")

    def __call__(self, *args, **kwargs):
        return None


for _name in (
    "pyaudio", "fluidsynth", "librosa", "pydub", "bokeh", "bokeh.plotting", "bokeh.io",
    "IPython", "IPython.display", "pandas",
):  # fmt: skip
    _module = _Stub(_name)
    _module.__path__ = []
    sys.modules.setdefault(_name, _module)

import numpy as np  # noqa: E402
from mujoco_utils import composer_utils  # noqa: E402
from robopianist.music import midi_file  # noqa: E402
from robopianist.suite.tasks import piano_with_shadow_hands  # noqa: E402

TICKS_PER_SECOND = 1920  # piano_score.midi writes 960 ticks per beat at 120 bpm
NUM_KEYS = 88


def load_midi(path: str, fingers) -> midi_file.MidiFile:
    """RoboPianist's reading of ``path``; the fingers (which a MIDI file cannot carry for
    RoboPianist) are set on its notes by (pitch, onset tick)."""
    midi = midi_file.MidiFile.from_file(path)
    by_onset = {}
    for pitch, tick, finger in fingers:
        by_onset.setdefault((int(pitch), int(tick)), []).append(int(finger))
    for note in midi.seq.notes:
        key = (note.pitch, round(note.start_time * TICKS_PER_SECOND))
        if by_onset.get(key):
            note.part = by_onset[key].pop(0)
    return midi


def flat_observation(observation) -> np.ndarray:
    return np.concatenate(
        [np.asarray(observation[key], np.float64).reshape(-1) for key in sorted(observation)]
    )


def play(request: dict, out: str) -> None:
    midi = load_midi(request["midi"], request["fingers"])
    commands = np.load(request["commands"])
    task = piano_with_shadow_hands.PianoWithShadowHands(midi=midi, **request["options"])
    env = composer_utils.Environment(
        task=task, random_state=0, strip_singleton_obs_buffer_dim=True, legacy_step=True
    )
    hands = (task.right_hand, task.left_hand)

    def hand_joints():
        return np.concatenate([hand.observables.joints_pos(env.physics) for hand in hands])

    timestep = env.reset()
    records = {"obs": [flat_observation(timestep.observation)], "reset_joints": hand_joints()}
    steps = {"joints": [], "activation": [], "key_state": [], "sustain": [], "obs": [],
             "episode_start": []}  # fmt: skip
    terms = {name: [] for name in task.reward_fn.reward_fns}
    terms["total"] = []
    new_episode = True
    for command in commands:
        if timestep.last():
            timestep = env.reset()
            new_episode = True
        steps["episode_start"].append(new_episode)
        new_episode = False
        timestep = env.step(command)
        steps["joints"].append(hand_joints())
        steps["activation"].append(task.piano.activation.copy())
        steps["key_state"].append(task.piano.normalized_state.copy())
        steps["sustain"].append(float(task.piano.sustain_state[0]))
        steps["obs"].append(flat_observation(timestep.observation))
        for name, value in task.reward_fn.reward_terms.items():
            terms[name].append(float(value))
        terms["total"].append(float(timestep.reward))
    arrays = {f"step_{k}": np.asarray(v) for k, v in steps.items()}
    arrays.update({f"reward_{k}": np.asarray(v) for k, v in terms.items()})
    arrays["reset_obs"] = records["obs"][0]
    arrays["reset_joints"] = records["reset_joints"]
    model = env.physics.model
    for field in ("body_pos", "body_quat", "body_mass", "geom_size", "geom_pos", "jnt_range",
                  "dof_damping", "actuator_ctrlrange", "qpos0"):  # fmt: skip
        arrays[f"model_{field}"] = np.array(getattr(model, field))
    np.savez(out, **arrays)


def goals(request: dict, out: str) -> None:
    dt = request["control_timestep"]
    arrays = {}
    for name, piece in request["pieces"].items():
        midi = load_midi(piece["midi"], piece["fingers"])
        trajectory = midi_file.NoteTrajectory.from_midi(midi, dt)
        keys = np.zeros((len(trajectory.notes), NUM_KEYS), bool)
        fingers = np.full((len(trajectory.notes), NUM_KEYS), -1, np.int8)
        for t, frame in enumerate(trajectory.notes):
            for note in frame:
                keys[t, note.key] = True
                fingers[t, note.key] = note.fingering
        arrays[f"{name}/keys"] = keys
        arrays[f"{name}/sustain"] = np.asarray(trajectory.sustains, bool)
        arrays[f"{name}/fingers"] = fingers
        arrays[f"{name}/has_fingering"] = np.asarray(midi.has_fingering())
        arrays[f"{name}/sustain_events"] = np.asarray(
            sum(1 for cc in midi.seq.control_changes if cc.control_number == 64)
        )
    np.savez(out, **arrays)


def main() -> None:
    if sys.argv[1] == "--probe":  # the imports above worked
        return
    request_path, out = sys.argv[1], sys.argv[2]
    with open(request_path) as stream:
        request = json.load(stream)
    {"play": play, "goals": goals}[request["mode"]](request, out)


if __name__ == "__main__":
    main()

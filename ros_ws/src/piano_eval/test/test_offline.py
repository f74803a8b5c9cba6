"""Offline evaluation of bags written here: pairing, damage, missing topics, outputs, audio."""

import hashlib
import json
import shutil
import sys
import wave
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from matplotlib.colors import to_rgb
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message

from piano_eval import audio, evaluate_cli, report_plots
from piano_eval.bag import (
    BagDamagedWarning,
    BagTopicError,
    BagWriter,
    read_messages,
)
from piano_eval.metrics import is_applicable, precision_recall_f1
from piano_eval.offline import OfflineEvaluationError, evaluate_bag
from piano_score.music import load_score

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cdr_bytes import cdr_bytes  # noqa: E402

KEYS = 88
LOOKAHEAD = 2
DT_NS = 50_000_000
T0 = 1_800_000_000_000_000_000


@pytest.fixture
def interfaces():
    from piano_interfaces.msg import EpisodeEvent, GoalWindow, KeyboardState

    return EpisodeEvent, GoalWindow, KeyboardState


class Performance:
    """A random episode: goal frames 0..T-1 and played states 0..T (state k + 1 answers k)."""

    def __init__(self, rng, episode: int, steps: int, piece: str):
        self.episode, self.steps, self.piece = episode, steps, piece
        self.goal_keys = rng.random((steps + LOOKAHEAD + 1, KEYS)) < 0.05
        self.goal_sustain = rng.random(steps + LOOKAHEAD + 1) < 0.3
        self.state_keys = rng.random((steps + 1, KEYS)) < 0.05
        self.state_keys[1:] |= self.goal_keys[:steps] & (rng.random((steps, KEYS)) < 0.7)
        self.state_sustain = rng.random(steps + 1) < 0.3

    def expected(self) -> dict:
        """The report, from the batch metric of goal k against state k + 1."""
        goal, played = self.goal_keys[: self.steps], self.state_keys[1 : self.steps + 1]
        keys = precision_recall_f1(goal, played)
        goal_sustain = self.goal_sustain[: self.steps, None]
        sustain = precision_recall_f1(goal_sustain, self.state_sustain[1 : self.steps + 1, None])
        if not is_applicable(goal_sustain):
            sustain = (None, None, None)
        return {
            "piece": self.piece,
            "episode": self.episode,
            "steps": self.steps,
            "key_precision": keys[0],
            "key_recall": keys[1],
            "key_f1": keys[2],
            "sustain_applicable": is_applicable(goal_sustain),
            "sustain_precision": sustain[0],
            "sustain_recall": sustain[1],
            "sustain_f1": sustain[2],
            "wrong_notes": int((~goal & played).sum()),
            "missed_notes": int((goal & ~played).sum()),
        }

    def messages(self, interfaces, rng):
        """(topic, message) in a plausible arrival order: jittered, with repeats, END early."""
        EpisodeEvent, GoalWindow, KeyboardState = interfaces
        stream = [("/piano/episode", EpisodeEvent(event=EpisodeEvent.START, episode=self.episode))]
        for step in range(self.steps + 1):
            state = KeyboardState(episode=self.episode, step=step)
            state.header.stamp.sec, state.header.stamp.nanosec = divmod(
                (self.episode * 1000 + step) * DT_NS, 1_000_000_000
            )
            state.key_activation = self.state_keys[step].tolist()
            state.sustain_activation = bool(self.state_sustain[step])
            window = slice(step, step + LOOKAHEAD + 1)
            goal = GoalWindow(episode=self.episode, step=step, lookahead=LOOKAHEAD)
            goal.keys = self.goal_keys[window].ravel().tolist()
            goal.sustain = self.goal_sustain[window].tolist()
            goal.piece = self.piece
            pair = [("/piano/keyboard", state), ("/piano/goal", goal)]
            stream += pair if rng.random() < 0.5 else pair[::-1]
            if step == 0:
                stream += pair  # the sim publishes an unanswered state again
        end = EpisodeEvent(event=EpisodeEvent.END, episode=self.episode, step=self.steps, seed=7)
        stream.insert(len(stream) - 3, ("/piano/episode", end))  # overtakes the last states
        return stream


def write_bag(path, messages, types, flush_interval=1.0):
    with BagWriter(path, compression="none", flush_interval=flush_interval) as writer:
        for topic, type_name in types.items():
            writer.add_topic(topic, type_name)
        for i, (topic, msg) in enumerate(messages):
            writer.write(topic, cdr_bytes(msg), T0 + i * 1_000_000)
    return path


TYPES = {
    "/piano/episode": "piano_interfaces/msg/EpisodeEvent",
    "/piano/keyboard": "piano_interfaces/msg/KeyboardState",
    "/piano/goal": "piano_interfaces/msg/GoalWindow",
}


@pytest.fixture
def two_episodes(interfaces, tmp_path):
    rng = np.random.default_rng(4)
    performances = [Performance(rng, 0, 30, "etude"), Performance(rng, 1, 25, "etude")]
    messages = [m for p in performances for m in p.messages(interfaces, rng)]
    return write_bag(tmp_path / "run", messages, TYPES, flush_interval=0.0), performances


def test_every_episode_scores_goal_k_against_state_k_plus_1(two_episodes):
    bag, performances = two_episodes
    evaluation = evaluate_bag(bag)
    assert evaluation.damage is None
    assert [r.episode for r in evaluation.episodes] == [0, 1]
    for result, performance in zip(evaluation.episodes, performances):
        assert result.complete
        assert result.report == {**performance.expected(), "terminated": False, "seed": 7}
        assert result.control_timestep == pytest.approx(DT_NS / 1e9)
        assert (result.played_frames[:, :KEYS] == performance.state_keys[1:]).all()
        assert (result.goal_frames[:, KEYS] == performance.goal_sustain[: performance.steps]).all()
        assert result.step_key_f1.mean() == pytest.approx(result.report["key_f1"])
    assert evaluation.report()["incomplete_episodes"] == []


def test_cli_writes_the_report_figures_and_midi_and_leaves_the_bag_alone(two_episodes, tmp_path):
    bag, performances = two_episodes
    before = digest(bag)
    out = tmp_path / "out"
    assert evaluate_cli.main([str(bag), "-o", str(out), "--no-audio"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert [e["episode"] for e in report["episodes"]] == [0, 1]
    assert report["episodes"][1]["key_f1"] == performances[1].expected()["key_f1"]
    for episode in (0, 1):
        for name in ("piano_roll.png", "f1.png"):
            assert (out / f"episode_{episode}_{name}").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert not (out / f"episode_{episode}_played.wav").exists()
    # the MIDI file gives back what was played, read by piano_score's own reader
    played = load_score(out / "episode_1_played.mid").trajectory(0.05, fingering="none")
    expected = performances[1].state_keys[1:]
    assert (played.keys[: len(expected)] == expected).all()
    assert not played.keys[len(expected) :].any()
    assert (played.sustain[: len(expected)] == performances[1].state_sustain[1:]).all()
    assert digest(bag) == before
    default = bag.with_name("run_evaluation")
    assert evaluate_cli.main([str(bag / "run_0.mcap"), "--no-audio"]) == 0
    assert (default / "report.json").is_file()
    assert evaluate_cli.main([str(bag), "-o", str(bag / "inside")]) == 1
    assert not (bag / "inside").exists() and digest(bag) == before


def test_a_piece_without_pedal_reports_its_pedal_as_not_applicable(interfaces, tmp_path, capsys):
    rng = np.random.default_rng(5)
    performance = Performance(rng, 0, 20, "no_pedal")
    performance.goal_sustain[:] = False
    performance.state_sustain[:] = False
    bag = write_bag(tmp_path / "bag", performance.messages(interfaces, rng), TYPES)
    (result,) = evaluate_bag(bag).episodes
    assert result.report == {**performance.expected(), "terminated": False, "seed": 7}
    assert result.report["sustain_applicable"] is False and result.report["sustain_f1"] is None
    out = tmp_path / "out"
    assert evaluate_cli.main([str(bag), "-o", str(out), "--no-audio"]) == 0
    assert "sustain F1 n/a" in capsys.readouterr().out
    (episode,) = json.loads((out / "report.json").read_text())["episodes"]
    assert episode["sustain_f1"] is None and episode["sustain_precision"] is None
    assert (out / "episode_0_f1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_episode_recorded_from_its_middle_is_listed_with_the_reason(
    interfaces, tmp_path, capsys
):
    rng = np.random.default_rng(6)
    first, second = Performance(rng, 0, 20, "etude"), Performance(rng, 1, 10, "etude")
    late = first.messages(interfaces, rng)[15:]  # the recorder came at about step 6
    bag = write_bag(tmp_path / "bag", late + second.messages(interfaces, rng), TYPES)
    evaluation = evaluate_bag(bag)
    assert [r.episode for r in evaluation.episodes] == [1]
    [(episode, reason)] = evaluation.skipped
    assert episode == 0 and reason.startswith("its start was missed: its first")
    out = tmp_path / "out"
    assert evaluate_cli.main([str(bag), "-o", str(out), "--no-audio"]) == 0
    assert f"evaluate: episode 0 not scored: {reason}" in capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    assert report["skipped_episodes"] == [{"episode": 0, "reason": reason}]


def test_a_truncated_bag_reports_the_damage_and_evaluates_its_prefix(
    two_episodes, interfaces, tmp_path, capsys
):
    bag, performances = two_episodes
    data = (bag / "run_0.mcap").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut_0.mcap").write_bytes(data[: len(data) // 3])  # inside episode 0
    before = digest(cut)
    evaluation = evaluate_bag(cut)
    assert "truncated" in evaluation.damage
    (result,) = evaluation.episodes
    assert not result.complete
    # steps 0..k-1 are scored: the first k goals and states 1..k are readable, goal k or
    # state k + 1 is not
    _, GoalWindow, KeyboardState = interfaces
    classes = {"/piano/goal": GoalWindow, "/piano/keyboard": KeyboardState}
    with pytest.warns(BagDamagedWarning, match="truncated"):
        readable = {
            (m.topic, deserialize_message(m.data, classes[m.topic]).step)
            for m in read_messages(cut, classes)
        }
    scored = 0
    while {("/piano/goal", scored), ("/piano/keyboard", scored + 1)} <= readable:
        scored += 1
    assert 0 < scored < performances[0].steps
    prefix = Performance.__new__(Performance)
    vars(prefix).update(vars(performances[0]), steps=scored)
    assert result.report == prefix.expected()
    assert evaluate_cli.main([str(cut), "-o", str(tmp_path / "out"), "--no-audio"]) == 2
    assert "damaged" in capsys.readouterr().err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["episodes"] == [] and report["incomplete_episodes"] == [result.report]
    assert report["damage"] == evaluation.damage
    assert digest(cut) == before


def test_a_corrupt_chunk_ends_the_readable_part(two_episodes, tmp_path):
    bag, performances = two_episodes
    data = bytearray((bag / "run_0.mcap").read_bytes())
    with open(bag / "run_0.mcap", "rb") as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes, key=chunk_start)
    chunk = chunks[len(chunks) * 3 // 4]  # one message per chunk: a state or goal of episode 1
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 16] = bytes(b ^ 0xFF for b in data[middle : middle + 16])
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "broken_0.mcap").write_bytes(bytes(data))
    evaluation = evaluate_bag(broken)
    assert evaluation.damage and "broken_0.mcap" in evaluation.damage
    first, second = evaluation.episodes
    assert first.complete and first.report["key_f1"] == performances[0].expected()["key_f1"]
    assert not second.complete and second.report["steps"] < performances[1].steps


@pytest.mark.parametrize("missing", ["/piano/goal", "/piano/keyboard"])
def test_a_bag_without_a_needed_topic_names_it(interfaces, tmp_path, capsys, missing):
    performance = Performance(np.random.default_rng(1), 0, 5, "etude")
    messages = performance.messages(interfaces, np.random.default_rng(2))
    types = {topic: name for topic, name in TYPES.items() if topic != missing}
    bag = write_bag(tmp_path / "bag", [m for m in messages if m[0] != missing], types)
    with pytest.raises(OfflineEvaluationError, match=f"no {missing} messages"):
        evaluate_bag(bag)
    assert evaluate_cli.main([str(bag), "-o", str(tmp_path / "out")]) == 1
    assert missing in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_topic_of_the_wrong_type_is_refused(interfaces, tmp_path):
    from std_msgs.msg import String

    performance = Performance(np.random.default_rng(1), 0, 5, "etude")
    messages = [
        (topic, String(data="x") if topic == "/piano/goal" else msg)
        for topic, msg in performance.messages(interfaces, np.random.default_rng(2))
    ]
    bag = write_bag(tmp_path / "bag", messages, {**TYPES, "/piano/goal": "std_msgs/msg/String"})
    with pytest.raises(BagTopicError, match="/piano/goal has type std_msgs/msg/String"):
        evaluate_bag(bag)


def test_without_fluidsynth_everything_but_the_wav_is_written(
    two_episodes, tmp_path, monkeypatch, capsys
):
    bag, _ = two_episodes
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    out = tmp_path / "out"
    assert evaluate_cli.main([str(bag), "-o", str(out)]) == 0
    (problem,) = [line for line in capsys.readouterr().err.splitlines() if "audio" in line]
    assert "fluidsynth" in problem and "fluid-soundfont-gm" in problem
    assert (out / "episode_1_piano_roll.png").is_file() and (
        out / "episode_1_played.mid"
    ).is_file()
    assert not list(out.glob("*.wav"))


@pytest.mark.skipif(shutil.which("fluidsynth") is None, reason="fluidsynth is not installed")
def test_the_wav_lasts_the_performance_and_sounds_where_keys_are_down(tmp_path):
    try:
        audio.find_soundfont()
    except audio.AudioUnavailableError as error:
        pytest.skip(str(error))
    frames = np.zeros((40, KEYS + 1), dtype=bool)
    frames[10:20, 39] = True  # middle C for 0.5 s from 0.5 s
    frames[10:30, KEYS] = True
    audio.write_midi(frames, 0.05, tmp_path / "c.mid")
    audio.render_wav(tmp_path / "c.mid", tmp_path / "c.wav", 2.0)
    rate, samples = read_wav(tmp_path / "c.wav")
    assert len(samples) == round((2.0 + audio.RELEASE_TAIL_S) * rate)
    assert rms(samples, rate, 0.0, 0.45) < 10  # fluidsynth's noise floor is about 1
    assert rms(samples, rate, 0.55, 0.95) > 100


def test_the_piano_roll_marks_wrong_and_missed_notes_in_their_colours(tmp_path):
    goal = np.zeros((20, KEYS + 1), dtype=bool)
    played = np.zeros_like(goal)
    goal[0:10, 40] = played[0:10, 40] = True
    played[5:15, 44] = True  # wrong
    goal[10:20, 47] = True  # missed
    goal[:, KEYS] = True  # the pedal is asked for and never pressed
    cells = report_plots.roll_cells(goal, played)
    assert (cells[0:10, 40] == report_plots.CORRECT).all()
    assert (cells[5:15, 44] == report_plots.WRONG).all()
    assert (cells[10:20, 47] == report_plots.MISSED).all()
    assert (cells[:, KEYS] == report_plots.MISSED).all()
    assert (np.count_nonzero(cells != report_plots.SILENT)) == 10 + 10 + 10 + 20
    report_plots.save_piano_roll(tmp_path / "roll.png", goal, played, 0.05)
    pixels = (matplotlib.image.imread(tmp_path / "roll.png")[..., :3] * 255).round()
    for cell in (report_plots.CORRECT, report_plots.WRONG, report_plots.MISSED):
        colour = np.array(to_rgb(report_plots.CELL_COLOURS[cell])) * 255
        assert (np.abs(pixels - colour.round()).max(axis=-1) < 2).sum() > 1000, cell


def chunk_start(chunk) -> int:
    return chunk.chunk_start_offset


def digest(bag) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(bag.iterdir())}


def read_wav(path):
    with wave.open(str(path), "rb") as reader:
        rate, channels = reader.getframerate(), reader.getnchannels()
        data = np.frombuffer(reader.readframes(reader.getnframes()), dtype=np.int16)
    return rate, data.reshape(-1, channels).astype(float)


def rms(samples, rate, start: float, end: float) -> float:
    return float(np.sqrt((samples[int(start * rate) : int(end * rate)] ** 2).mean()))

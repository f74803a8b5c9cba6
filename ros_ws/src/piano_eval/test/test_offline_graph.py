"""A recorded run of the real graph: what the bag holds, offline = live, replay, audio.

sim_node, score_node (a 2 s piece written here), a driver that presses keys, evaluator_node and
the recorder run as separate processes in one ROS domain; the test process listens too.
"""

import json
import shutil
import sys
import wave
from pathlib import Path

import mido
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader

from piano_eval import audio
from piano_eval.bag import info, read_so_far
from piano_eval.bag_ros import matching_qos

TEST_DIR = Path(__file__).resolve().parent
sys.path.insert(0, str(TEST_DIR))
from driver import command  # noqa: E402
from waiting import wait_until  # noqa: E402

STEPS = 41  # a 2 s piece at 20 Hz: int(2.0 * 20 + 1) frames
TYPES = {
    "/piano/keyboard": "piano_interfaces/msg/KeyboardState",
    "/piano/goal": "piano_interfaces/msg/GoalWindow",
    "/piano/command": "piano_interfaces/msg/HandCommand",
    "/piano/episode": "piano_interfaces/msg/EpisodeEvent",
}


def write_piece(path: Path) -> Path:
    """C#5 at 0.5 s, middle C with the pedal at 1.0 s, C#5 + D#5 at 1.5 s (0.5 s each)."""
    midi = mido.MidiFile(ticks_per_beat=480)  # 120 bpm: a beat is 0.5 s
    track = mido.MidiTrack()
    midi.tracks.append(track)
    events = [
        (1, "note_on", 73), (2, "note_off", 73), (2, "note_on", 60), (2, "pedal", 127),
        (3, "note_off", 60), (3, "pedal", 0), (3, "note_on", 73), (3, "note_on", 75),
        (4, "note_off", 73), (4, "note_off", 75),
    ]  # fmt: skip
    now = 0
    for beat, kind, value in events:
        delta, now = beat * 480 - now, beat * 480
        if kind == "pedal":
            track.append(mido.Message("control_change", control=64, value=value, time=delta))
        else:
            track.append(mido.Message(kind, note=value, velocity=80, time=delta))
    midi.save(path)
    return path


def once_per_step(messages: list, msg_class) -> list:
    """The messages with the later copies of a step dropped (the sim repeats unanswered states).

    A copy must be the same bytes as the first.
    """
    first, kept = {}, []
    for data in messages:
        msg = deserialize_message(data, msg_class)
        key = (msg.episode, msg.step) if hasattr(msg, "step") else (msg.episode, msg.event)
        if key in first:
            assert first[key] == data, f"a repeat of {key} differs"
            continue
        first[key] = data
        kept.append(data)
    return kept


CONTENT_FIELDS = (
    "episode", "step", "event", "seed", "terminated", "key_activation", "key_state",
    "sustain_activation", "keys", "sustain", "lookahead", "piece", "position",
)  # fmt: skip


def content(msg) -> dict:
    """The fields of a decoded message as plain values, whichever reader decoded it."""
    return {
        name: np.asarray(getattr(msg, name)).tolist()
        for name in CONTENT_FIELDS
        if hasattr(msg, name)
    }


@pytest.fixture
def recorded_run(graph, ros_node, tmp_path):
    """Runs one episode of the graph; the bag, the live report, what the test heard."""
    from piano_interfaces.msg import EpisodeEvent, GoalWindow, HandCommand, KeyboardState

    classes = {
        "/piano/keyboard": KeyboardState,
        "/piano/goal": GoalWindow,
        "/piano/command": HandCommand,
        "/piano/episode": EpisodeEvent,
    }
    heard = {topic: [] for topic in TYPES}
    for topic, msg_class in classes.items():
        latched = topic == "/piano/episode"
        qos = matching_qos(reliable=True, transient_local=latched, depth=1000)
        ros_node.create_subscription(msg_class, topic, heard[topic].append, qos, raw=True)
    bag, live = tmp_path / "bag", tmp_path / "live" / "report.json"
    graph.ros2("run", "piano_eval", "evaluator_node", "--ros-args", "-p", f"report_path:={live}")
    recorder = graph.ros2("run", "piano_eval", "record", "-o", bag, "--flush-interval", "0.1")
    piece = write_piece(tmp_path / "piece.mid")
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={piece}")
    graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")

    def everyone_hears_the_sim():
        topics = {m.topic for m in read_so_far(bag, TYPES)}
        return (
            heard["/piano/keyboard"]
            and heard["/piano/goal"]
            and {"/piano/keyboard", "/piano/goal"} <= topics
        )

    # Until the driver answers, the sim repeats state 0 every second.
    wait_until(everyone_hears_the_sim, 40, "state 0 in the bag and here", ros_node.spin_until)
    # the driver waits for the sim, the recorder and this test on the command topic
    driver = graph.start(sys.executable, TEST_DIR / "driver.py", "--wait-for-subscribers", "3")

    def episode_recorded():
        ends = [m for m in read_so_far(bag, TYPES) if m.topic == "/piano/episode"]
        return live.is_file() and len(ends) == 2 and len(heard["/piano/episode"]) == 2

    wait_until(episode_recorded, 40, "the END event and the live report", ros_node.spin_until)
    driver.wait_for(f"answered 0 {STEPS}")
    ros_node.spin_until(lambda: len(heard["/piano/command"]) > STEPS, timeout=5)
    assert recorder.stop() == 0, recorder.output
    return bag, json.loads(live.read_text()), heard, classes


def test_a_recorded_run_is_what_was_published_and_evaluates_as_live(
    recorded_run, graph, tmp_path, python
):
    bag, live_report, heard, classes = recorded_run
    assert live_report["steps"] == STEPS and not live_report["terminated"]
    assert 0 < live_report["key_f1"] < 1 and live_report["wrong_notes"] > 0

    # Reader 1, rosbags: the raw messages of each topic are those this test received.
    recorded = {topic: [] for topic in TYPES}
    by_rosbags = {topic: [] for topic in TYPES}
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, _, raw in reader.messages():
            if connection.topic in recorded:
                recorded[connection.topic].append(bytes(raw))
                by_rosbags[connection.topic].append(reader.deserialize(raw, connection.msgtype))
    assert {topic: types[topic] for topic in TYPES} == TYPES
    for topic, msg_class in classes.items():
        assert once_per_step(recorded[topic], msg_class) == once_per_step(heard[topic], msg_class)
        assert recorded[topic], topic

    # Reader 2, mcap_ros2: the same messages in the same order, decoded by the bag's schemas.
    decoded = {topic: [] for topic in TYPES}
    with open(bag / "bag_0.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages(topics=list(TYPES)):
            assert schema.name == TYPES[channel.topic]
            decoded[channel.topic].append(msg)
    for topic in TYPES:
        assert [content(m) for m in decoded[topic]] == [content(m) for m in by_rosbags[topic]]
    states = decoded["/piano/keyboard"]
    steps = [m.step for m in states]
    first = steps.count(0)
    assert steps == [0] * first + list(range(1, STEPS + 1))  # repeats of state 0, then 1..T
    goals = [m.step for m in decoded["/piano/goal"]]
    assert goals == [0] * goals.count(0) + list(range(1, STEPS + 1))  # the sim's final state too
    commands = decoded["/piano/command"]
    assert [m.step for m in commands] == list(range(STEPS + 1))
    assert all(list(m.position) == command(m.step) for m in commands)
    assert [(m.event, m.step) for m in decoded["/piano/episode"]] == [(0, 0), (1, STEPS)]
    played = np.array([m.key_activation for m in states[first:]])
    assert played.any() and played.shape == (STEPS, 88)

    # The nodes' parameters, as the run's configuration.
    parameters = {
        node: json.loads(values) for node, values in info(bag).metadata["parameters"].items()
    }
    assert parameters["/score_node"]["piece"] == str(tmp_path / "piece.mid")
    assert parameters["/sim_node"]["max_episodes"] == 1
    assert parameters["/evaluator_node"]["report_path"] == str(tmp_path / "live" / "report.json")
    assert "/driver" in parameters and "/_recorder_parameters" not in parameters

    # Offline evaluation equals the live report.
    out = tmp_path / "evaluation"
    result = graph.run("ros2", "run", "piano_eval", "evaluate", bag, "-o", out)
    assert result.returncode == 0, result.stderr
    offline = json.loads((out / "report.json").read_text())
    assert offline["damage"] is None and offline["incomplete_episodes"] == []
    assert offline["episodes"] == [live_report]

    # The WAV: the performance plus the release tail, sounding where keys were down.
    if shutil.which("fluidsynth") is None:
        pytest.skip("fluidsynth is not installed: the WAV is not checked")
    with wave.open(str(out / "episode_0_played.wav"), "rb") as reader:
        rate = reader.getframerate()
        samples = np.frombuffer(reader.readframes(reader.getnframes()), dtype=np.int16)
    samples = samples.reshape(-1, reader.getnchannels()).astype(float)
    assert len(samples) == round((STEPS * 0.05 + audio.RELEASE_TAIL_S) * rate)
    pressed = np.flatnonzero(played[1:].any(axis=1))  # played frame k: state k + 1

    def rms(first_frame, last_frame):
        window = samples[int(first_frame * 0.05 * rate) : int(last_frame * 0.05 * rate)]
        return float(np.sqrt((window**2).mean()))

    assert rms(pressed[0], pressed[0] + 4) > 100
    assert rms(0, pressed[0]) < 10


def test_a_replayed_bag_gives_a_fresh_live_evaluator_the_offline_numbers(
    recorded_run, make_graph, tmp_path, python
):
    bag, live_report, _, _ = recorded_run
    replay = make_graph()
    report = tmp_path / "replayed" / "report.json"
    evaluator = replay.ros2(
        "run", "piano_eval", "evaluator_node", "--ros-args", "-p", f"report_path:={report}"
    )
    evaluator.wait_for("evaluating every episode")
    player = replay.ros2(
        "run", "piano_eval", "play", bag, "--rate", "4", "--wait-for-subscribers", "10",
        "--topics", "/piano/goal", "/piano/keyboard", "/piano/episode",
    )  # fmt: skip
    assert player.wait(timeout=30) == 0, player.output
    wait_until(report.is_file, 10, "the replayed report")
    offline = replay.run(
        "ros2", "run", "piano_eval", "evaluate", bag, "--no-audio", "-o", tmp_path / "o"
    )
    assert offline.returncode == 0, offline.stderr
    assert json.loads(report.read_text()) == live_report
    assert json.loads((tmp_path / "o" / "report.json").read_text())["episodes"] == [live_report]


def test_a_recorder_started_after_the_episode_still_records_it_whole(graph, tmp_path):
    """The graph's publishers keep their last 1000 steps for late listeners such as the recorder,
    so discovery matching the recorder late (here: after the whole episode) loses nothing."""
    piece = write_piece(tmp_path / "piece.mid")
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={piece}")
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")
    driver = graph.start(sys.executable, TEST_DIR / "driver.py", "--wait-for-subscribers", "1")
    driver.wait_for(f"answered 0 {STEPS}", timeout=60)
    sim.wait_for("episode 0 ended")
    bag = tmp_path / "late_bag"
    recorder = graph.ros2("run", "piano_eval", "record", "-o", bag, "--flush-interval", "0.1")

    from piano_interfaces.msg import EpisodeEvent, GoalWindow, HandCommand, KeyboardState

    classes = {"/piano/keyboard": KeyboardState, "/piano/goal": GoalWindow,
               "/piano/command": HandCommand, "/piano/episode": EpisodeEvent}  # fmt: skip

    def steps_recorded(topic):
        recorded = [m.data for m in read_so_far(bag, TYPES) if m.topic == topic]
        return [deserialize_message(data, classes[topic]).step for data in recorded]

    # each stream's history comes when discovery matches its publisher, one after the other
    for topic in ("/piano/command", "/piano/goal", "/piano/keyboard"):
        wait_until(
            lambda topic=topic: STEPS in steps_recorded(topic), 30, f"step {STEPS} of {topic}"
        )
    wait_until(lambda: len(steps_recorded("/piano/episode")) == 2, 10, "both episode events")
    assert recorder.stop() == 0, recorder.output
    keyboard = steps_recorded("/piano/keyboard")
    assert keyboard == [0] * keyboard.count(0) + list(range(1, STEPS + 1))
    assert steps_recorded("/piano/command") == list(range(STEPS + 1))
    goals = steps_recorded("/piano/goal")
    assert goals == [0] * goals.count(0) + list(range(1, STEPS + 1))

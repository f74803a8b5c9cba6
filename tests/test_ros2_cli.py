"""The ros2 stand-in's command line and graph listings, with real processes and real DDS."""

import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from piano_eval.bag import BagWriter, read_so_far

TALKER = Path(__file__).with_name("graph_talker.py")
# Five nodes in as many namespaces, each publishing on its relative topic `chatter`.
TALKERS = [
    ("alpha", "/"),
    ("beta", "/lab"),
    ("gamma", "/piano"),
    ("delta", "/piano/left"),
    ("epsilon", "/piano/right"),
]


def in_namespace(namespace: str, name: str) -> str:
    return namespace.rstrip("/") + "/" + name


def test_node_and_topic_list_show_the_whole_graph_on_every_call(graph, ros_node, python):
    for name, namespace in TALKERS:
        graph.start(python, TALKER, name, "chatter", "--namespace", namespace)
    nodes = {in_namespace(ns, name) for name, ns in TALKERS} | {
        ros_node.get_fully_qualified_name()
    }

    def seen_by_this_test():
        return {in_namespace(ns, name) for name, ns in ros_node.get_node_names_and_namespaces()}

    assert ros_node.spin_until(lambda: nodes <= seen_by_this_test(), timeout=30)
    for call in range(1, 21):
        listed = graph.run("ros2", "node", "list")
        assert listed.returncode == 0, listed.stderr
        assert set(listed.stdout.split()) == nodes, f"call {call} of 20"
    topics = graph.run("ros2", "topic", "list")
    assert topics.returncode == 0, topics.stderr
    assert set(topics.stdout.split()) == {in_namespace(ns, "chatter") for _, ns in TALKERS} | {
        "/parameter_events",
        "/rosout",
    }


def wait_for_recorded(bag: Path, topics: set[str], recorder, timeout: float = 30.0) -> None:
    """Waits until the open bag holds a message of each topic (its flushed chunks do)."""
    deadline = time.monotonic() + timeout
    while not topics <= {message.topic for message in read_so_far(bag)}:
        assert recorder.running(), recorder.output
        assert time.monotonic() < deadline, f"{bag.name}: no {topics} yet\n{recorder.output}"
        time.sleep(0.05)


def message_counts(bag: Path) -> Counter:
    """Messages by topic, read with the mcap package's reader."""
    counts = Counter()
    for path in bag.glob("*.mcap"):
        with open(path, "rb") as stream:
            for _schema, channel, _message in make_reader(stream).iter_messages():
                counts[channel.topic] += 1
    return counts


def test_bag_record_takes_its_options_before_between_and_after_the_topics(graph, python, tmp_path):
    talkers = ["/piano/left", "/piano/right", "/other"]
    for i, topic in enumerate(talkers):
        graph.start(python, TALKER, f"talker_{i}", topic)
    recordings = {
        tmp_path / "all": (["-o", tmp_path / "all", "-a"], set(talkers)),
        tmp_path / "one": (["-o", tmp_path / "one", "/piano/left"], {"/piano/left"}),
        tmp_path / "two": (
            ["/piano/left", "-o", tmp_path / "two", "/piano/right"],
            {"/piano/left", "/piano/right"},
        ),
    }
    recorders = {bag: graph.ros2("bag", "record", *args) for bag, (args, _) in recordings.items()}
    for bag, (_, topics) in recordings.items():
        wait_for_recorded(bag, topics, recorders[bag])
    for recorder in recorders.values():
        assert recorder.stop() == 0, recorder.output  # SIGINT, as Ctrl-C
    for bag, (_, topics) in recordings.items():
        counts = message_counts(bag)
        if bag.name == "all":
            assert topics <= set(counts) and "/rosout" in counts, counts
        else:
            assert set(counts) == topics, counts
        assert all(counts[topic] > 0 for topic in topics), counts


def write_bag(path: Path, count: int, period_ns: int) -> Path:
    with BagWriter(path) as writer:
        writer.add_topic("/piano/replayed", "std_msgs/msg/String")
        for i in range(count):
            data = serialize_message(String(data=f"message {i}"))
            writer.write("/piano/replayed", data, 1_700_000_000_000_000_000 + i * period_ns)
    return path


def test_bag_play_at_a_rate_and_bag_info(graph, ros_node, tmp_path):
    bag = write_bag(tmp_path / "bag", count=11, period_ns=100_000_000)  # one second
    info = graph.run("ros2", "bag", "info", bag)
    assert info.returncode == 0, info.stderr
    assert "Topic: /piano/replayed | Type: std_msgs/msg/String | Count: 11" in info.stdout
    received = []  # (send time in ns, data): the player's pacing, whenever this test spins
    ros_node.create_subscription(
        String,
        "/piano/replayed",
        lambda msg, info: received.append((info["source_timestamp"], msg.data)),
        100,
    )
    player = graph.ros2("bag", "play", "--rate", "2", bag, "--wait-for-subscribers", "20")
    assert ros_node.spin_until(lambda: len(received) == 11, timeout=30), player.output
    assert player.wait(timeout=30) == 0, player.output
    assert [data for _, data in received] == [f"message {i}" for i in range(11)]
    span = (received[-1][0] - received[0][0]) / 1e9
    assert 0.4 < span < 0.8, span  # 0.5 s at rate 2; 1 s at rate 1


# Every verb, and options its --help must list.
HELP = {
    ("run",): ["--prefix"],
    ("pkg", "list"): ["--help"],
    ("pkg", "executables"): ["--full-path"],
    ("node", "list"): ["--spin-time", "--all"],
    ("topic", "list"): ["--spin-time", "--show-types"],
    ("topic", "echo"): ["--once", "--field", "--qos-reliability"],
    ("topic", "hz"): ["--window", "--qos-depth"],
    ("topic", "info"): ["--spin-time"],
    ("param", "list"): ["--spin-time"],
    ("param", "get"): ["--spin-time"],
    ("param", "set"): ["--spin-time"],
    ("bag", "record"): ["--output", "--all", "--compression-format", "--metadata"],
    ("bag", "play"): ["--rate", "--loop", "--topics", "--wait-for-subscribers"],
    ("bag", "info"): ["--help"],
    ("launch",): ["--help"],
}


@pytest.mark.parametrize("verb", HELP, ids=" ".join)
def test_help_of_every_verb_lists_its_options(graph, verb):
    result = graph.run("ros2", *verb, "--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"usage: ros2 {' '.join(verb)} ")
    for option in HELP[verb]:
        assert option in result.stdout, option


def test_help_of_the_commands_lists_their_verbs(graph):
    top = graph.run("ros2", "--help")
    assert top.returncode == 0 and all(f"    {c}" in top.stdout for c in ("run", "bag", "node"))
    bag = graph.run("ros2", "bag", "--help")
    assert bag.returncode == 0 and all(f"    {v} " in bag.stdout for v in ("record", "play"))


@pytest.mark.parametrize(
    "args, option",
    [
        (["bag", "play", "--rat", "2", "some_bag"], "--rat"),  # not taken for --rate
        (["bag", "record", "-o", "out", "--al"], "--al"),
        (["node", "list", "--bogus"], "--bogus"),
        (["run", "--bogus", "piano_eval", "record"], "--bogus"),
    ],
)
def test_an_unknown_option_is_named_on_one_line_after_the_usage(graph, args, option):
    result = graph.run("ros2", *args)
    assert result.returncode == 2
    verb = " ".join(args[: 1 if args[0] == "run" else 2])
    assert result.stderr.startswith(f"usage: ros2 {verb} ")
    assert result.stderr.splitlines()[-1] == f"ros2 {verb}: unrecognized option '{option}'"
    assert "Traceback" not in result.stderr


def test_record_refuses_options_after_a_double_dash_and_writes_nothing(graph, tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    result = subprocess.run(
        ["ros2", "bag", "record", "--", "-o", "X"],
        env=graph.env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "options may not follow '--' (got '-o')" in result.stderr.splitlines()[-1]
    assert list(cwd.iterdir()) == []  # no rosbag2_<time>/, no X/

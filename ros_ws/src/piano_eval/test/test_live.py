"""Graph tests: recorder and player against publishers and subscribers in other processes."""

import signal
import struct
import sys
import time
from pathlib import Path

import pytest
import rclpy
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Int32

from piano_eval.bag import BagDamagedWarning, BagWriter, info, read_messages, read_so_far, recover
from piano_eval.record import Recorder

sys.path.insert(0, str(Path(__file__).resolve().parent))
from waiting import wait_until  # noqa: E402

TALKER = Path(__file__).with_name("talker.py")


def counts_so_far(bag: Path) -> dict[str, list[int]]:
    """The Int32 values readable so far on /piano/count, by topic (the bag may be open)."""
    values: dict[str, list[int]] = {}
    for message in read_so_far(bag):
        values.setdefault(message.topic, []).append(
            struct.unpack_from("<i", message.data, 4)[0] if message.topic == "/piano/count" else 0
        )
    return values


def test_recorder_writes_every_message_of_another_process(graph, tmp_path):
    bag = tmp_path / "run"
    recorder = graph.start(
        sys.executable, "-m", "piano_eval.record", "-o", str(bag), "-p", "50",
        "--flush-interval", "0.1", "--metadata", "piece=twinkle", "--metadata", "seed=3",
    )  # fmt: skip
    talker = graph.start(sys.executable, TALKER, "--count", "40")
    assert talker.wait(timeout=30) == 0, talker.output
    wait_until(lambda: len(counts_so_far(bag).get("/piano/count", [])) == 40, 10, "40 counts")
    recorder.popen.send_signal(signal.SIGINT)
    # as a launcher escalating: must not cut the bag short
    recorder.popen.send_signal(signal.SIGTERM)
    assert recorder.wait(timeout=15) == 0, recorder.output

    summary = info(bag)
    assert summary.damage is None and (bag / "metadata.yaml").is_file()
    counts = {t.name: t.message_count for t in summary.topics}
    counts.pop("/parameter_events", None)  # recorded too: how many depends on discovery's pace
    assert counts == {
        "/piano/config": 1,
        "/piano/count": 40,
        "/piano/text": 40,
    }  # /other lies outside the /piano namespace
    assert summary.metadata["run_config"] == {"piece": "twinkle", "seed": "3"}
    assert "/talker" in summary.metadata["graph"]["nodes"]
    assert summary.metadata["graph"]["/piano/count"] == "std_msgs/msg/Int32 from /talker"
    with AnyReader([bag]) as reader:
        connections = {c.topic: c for c in reader.connections}
        decoded = [
            (c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages()
        ]
    assert [m.data for topic, m in decoded if topic == "/piano/count"] == list(range(40))
    assert [m.data for topic, m in decoded if topic == "/piano/text"] == [
        f"msg {i}" for i in range(40)
    ]
    latched = connections["/piano/config"].ext.offered_qos_profiles[0]
    assert latched.durability == QosDurability.TRANSIENT_LOCAL
    assert latched.reliability == QosReliability.RELIABLE
    with open(bag / "run_0.mcap", "rb") as stream:
        in_file_order = list(make_reader(stream).iter_messages(log_time_order=False))
    for _, channel, message in in_file_order:
        assert message.publish_time <= message.log_time  # DDS source time, then receive time
        if channel.topic == "/piano/count":
            assert message.sequence > 0
    # taken in batches, written in order of arrival across the topics
    log_times = [message.log_time for _, _, message in in_file_order]
    assert log_times == sorted(log_times)


class FailingLook(Recorder):
    """A recorder whose second look at the graph shuts its context down or fails."""

    def __init__(self, *args, shut_down: bool, **kwargs):
        self.looks, self.shut_down = 0, shut_down
        super().__init__(*args, **kwargs)

    def discover(self):
        self.looks += 1
        if self.looks == 2:
            if not self.shut_down:
                raise ValueError("a real failure")
            rclpy.shutdown(context=self.context)  # what a SIGTERM does, at any moment
        super().discover()


@pytest.mark.parametrize("shut_down", [True, False], ids=["shut down", "failure"])
def test_a_shutdown_during_a_look_at_the_graph_ends_the_recording(graph, tmp_path, shut_down):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=graph.domain_id)
    writer = BagWriter(tmp_path / "run")
    recorder = FailingLook(writer, lambda topic: True, context=context, shut_down=shut_down)
    try:
        if shut_down:
            recorder.run(polling_interval=0.0)  # the rcl calls after the shutdown fail
        else:
            with pytest.raises(ValueError, match="a real failure"):
                recorder.run(polling_interval=0.0)
        assert recorder.looks == 2
    finally:
        recorder.destroy_node()
        writer.close()
        rclpy.try_shutdown(context=context)


def test_killed_recorder_leaves_a_readable_prefix(graph, tmp_path):
    bag = tmp_path / "killed"
    recorder = graph.start(
        sys.executable, "-m", "piano_eval.record", "-o", str(bag), "/piano/count", "piano/text",
        "--flush-interval", "0.2",
    )  # fmt: skip
    graph.start(sys.executable, TALKER, "--count", "0")
    wait_until(lambda: len(counts_so_far(bag).get("/piano/count", [])) >= 30, 20, "30 counts")
    recorder.popen.kill()
    recorder.wait()

    with pytest.warns(BagDamagedWarning, match="truncated"):
        values = [
            struct.unpack_from("<i", m.data, 4)[0] for m in read_messages(bag, ["/piano/count"])
        ]
    assert len(values) >= 30
    assert values == list(range(len(values)))  # a gapless prefix of what was published
    report = recover(bag, tmp_path / "recovered")
    with AnyReader([report.out]) as reader:
        recovered = {c.topic: c.msgcount for c in reader.connections}
    assert recovered["/piano/count"] == len(values)
    assert report.message_count == sum(recovered.values())


def test_player_republishes_to_a_live_subscriber(graph, ros_node, tmp_path):
    bag, log_times = tmp_path / "replay", []
    with BagWriter(bag) as writer:
        writer.add_topic("/piano/count", "std_msgs/msg/Int32")
        for i in range(20):
            log_times.append(1_800_000_000_000_000_000 + i * 20_000_000)
            writer.write("/piano/count", b"\x00\x01\x00\x00" + struct.pack("<i", i), log_times[-1])
    counts, arrivals, clocks = [], [], []
    ros_node.create_subscription(
        Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 100
    )
    ros_node.create_subscription(
        Int32,
        "/piano/count",
        lambda m: (counts.append(m.data), arrivals.append(time.monotonic())),
        100,
    )
    player = graph.start(
        sys.executable, "-m", "piano_eval.play", bag, "--rate", "2", "--wait-for-subscribers", "10"
    )
    ros_node.spin_until(lambda: len(counts) == 20)
    assert player.wait(timeout=15) == 0, player.output
    assert counts == list(range(20))
    assert arrivals[-1] - arrivals[0] >= 0.9 * (19 * 0.020) / 2  # recorded timing at rate 2
    assert clocks and clocks == sorted(clocks) and set(clocks) <= set(log_times)
    assert clocks[-1] == log_times[-1]

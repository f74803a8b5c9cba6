"""The writer's bags, read back by our reader and by two independent ones (rosbags, mcap)."""

import os
import sys
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from builtin_interfaces.msg import Time
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosHistory, QosReliability
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from piano_eval.bag import (
    BagDamagedWarning,
    BagError,
    BagWriter,
    MessageDefinitionError,
    QosProfile,
    info,
    message_schema,
    read_messages,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cdr_bytes import cdr_bytes  # noqa: E402

T0 = 1_700_000_000_000_000_000
RULE = "\n" + "=" * 80 + "\n"


def share_text(package: str, name: str) -> str:
    share = Path(get_package_share_directory(package))
    return (share / "msg" / f"{name}.msg").read_text(encoding="utf-8")


def joint_state(i: int) -> JointState:
    names = ["rh_WRJ2", "rh_WRJ1", "lh_WRJ2"][: i % 4]
    # Empty velocity and effort: serialize_message would leave junk after such messages.
    return JointState(name=names, position=[0.1 * i + k for k in range(len(names))])


def write_sample_bag(path: Path, count: int = 30, **options) -> list[tuple[str, int, bytes]]:
    """Writes three interleaved topics; returns what was written, in order."""
    written = []
    with BagWriter(path, **options) as writer:
        writer.add_topic("/piano/joint_states", "sensor_msgs/msg/JointState")
        writer.add_topic(
            "/piano/text",
            "std_msgs/String",
            offered_qos_profiles=[
                QosProfile(history="keep_last", depth=5, durability="transient_local")
            ],
        )
        writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        writer.add_metadata("run_config", {"piece": "twinkle", "seed": "3"})
        for i in range(count):
            t = T0 + i * 10_000_000
            payloads = [
                ("/clock", t, serialize_message(Clock(clock=Time(sec=i, nanosec=7)))),
                ("/piano/joint_states", t + 1, cdr_bytes(joint_state(i))),
                ("/piano/text", t + 2, serialize_message(String(data=f"note {i}"))),
            ]
            for topic, log_time, data in payloads:
                writer.write(topic, data, log_time, publish_time=log_time - 5, sequence=i)
                written.append((topic, log_time, data))
    return written


@pytest.fixture
def sample_bag(tmp_path):
    bag = tmp_path / "sample"
    return bag, write_sample_bag(bag)


def test_layout_is_a_rosbag2_directory(sample_bag):
    bag, written = sample_bag
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "sample_0.mcap"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == "mcap"
    assert meta["ros_distro"] == "jazzy"
    assert meta["relative_file_paths"] == ["sample_0.mcap"]
    assert meta["message_count"] == len(written) == 90
    assert meta["starting_time"]["nanoseconds_since_epoch"] == T0
    assert meta["duration"]["nanoseconds"] == 29 * 10_000_000 + 2
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert counts == {"/piano/joint_states": 30, "/piano/text": 30, "/clock": 30}
    text = next(
        t["topic_metadata"]
        for t in meta["topics_with_message_count"]
        if t["topic_metadata"]["name"] == "/piano/text"
    )
    assert text["type"] == "std_msgs/msg/String"
    assert text["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert text["type_description_hash"].startswith("RIHS01_")
    assert meta["compression_format"] == "" and meta["compression_mode"] == ""


def test_our_reader_returns_exactly_what_was_written(sample_bag):
    bag, written = sample_bag
    messages = list(read_messages(bag, strict=True))
    assert [(m.topic, m.log_time, m.data) for m in messages] == written
    assert messages[1].type == "sensor_msgs/msg/JointState"
    only_text = list(read_messages(bag / "sample_0.mcap", topics=["/piano/text"]))
    assert [m.data for m in only_text] == [d for t, _, d in written if t == "/piano/text"]


def test_rosbags_reads_topics_qos_and_every_message(sample_bag):
    bag, written = sample_bag
    with AnyReader([bag]) as reader:
        connections = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in connections.items()} == {
            "/piano/joint_states": "sensor_msgs/msg/JointState",
            "/piano/text": "std_msgs/msg/String",
            "/clock": "rosgraph_msgs/msg/Clock",
        }
        assert all(c.msgcount == 30 for c in connections.values())
        qos = connections["/piano/text"].ext.offered_qos_profiles[0]
        assert qos.history == QosHistory.KEEP_LAST and qos.depth == 5
        assert qos.reliability == QosReliability.RELIABLE
        assert qos.durability == QosDurability.TRANSIENT_LOCAL
        read = [
            (c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()
        ]
    assert [(topic, t) for topic, t, _ in read] == [(topic, t) for topic, t, _ in written]
    states = [m for topic, _, m in read if topic == "/piano/joint_states"]
    assert [list(s.name) for s in states] == [joint_state(i).name for i in range(30)]
    assert [list(s.position) for s in states] == [list(joint_state(i).position) for i in range(30)]
    assert [m.data for topic, _, m in read if topic == "/piano/text"] == [
        f"note {i}" for i in range(30)
    ]
    assert [m.clock.sec for topic, _, m in read if topic == "/clock"] == list(range(30))


def test_mcap_reader_sees_ros2_profile_schemas_channels_and_metadata(sample_bag):
    bag, written = sample_bag
    with open(bag / "sample_0.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {
            "sensor_msgs/msg/JointState",
            "std_msgs/msg/String",
            "rosgraph_msgs/msg/Clock",
        }
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        # rosbag2's layout: the type, then each dependency depth first, named as in the field.
        assert schemas["sensor_msgs/msg/JointState"].data.decode() == (
            share_text("sensor_msgs", "JointState")
            + RULE + "MSG: std_msgs/Header\n" + share_text("std_msgs", "Header")
            + RULE + "MSG: builtin_interfaces/Time\n" + share_text("builtin_interfaces", "Time")
        )  # fmt: skip
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert (
                yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["reliability"]
                == "reliable"
            )
        decoded = [
            (c.topic, m.log_time, m.publish_time, m.sequence, d)
            for _, c, m, d in reader.iter_decoded_messages(log_time_order=False)
        ]
        records = list(reader.iter_metadata())
    assert [(topic, t) for topic, t, *_ in decoded] == [(topic, t) for topic, t, _ in written]
    assert all(publish == t - 5 for _, t, publish, _, _ in decoded)
    assert [seq for topic, _, _, seq, _ in decoded if topic == "/clock"] == list(range(30))
    assert [d.data for topic, *_, d in decoded if topic == "/piano/text"] == [
        f"note {i}" for i in range(30)
    ]
    assert [r.name for r in records] == ["rosbag2", "run_config", "rosbag2"]
    assert records[1].metadata == {"piece": "twinkle", "seed": "3"}
    at_open = yaml.safe_load(records[0].metadata["serialized_metadata"])
    at_close = yaml.safe_load(records[2].metadata["serialized_metadata"])
    assert at_open["starting_time"]["nanoseconds_since_epoch"] == 2**63 - 1
    assert at_open["message_count"] == 0 and at_open["topics_with_message_count"] == []
    assert at_close["message_count"] == 90 and at_close["ros_distro"] == "jazzy"


def test_dependencies_are_sorted_depth_first_and_written_once():
    text = message_schema("geometry_msgs/PoseWithCovarianceStamped").text
    sections = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
    assert sections == [
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]
    assert text.startswith(share_text("geometry_msgs", "PoseWithCovarianceStamped") + RULE)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_each_compression_round_trips(tmp_path, compression):
    bag = tmp_path / compression
    written = write_sample_bag(bag, count=5, compression=compression, chunk_size=256)
    with open(bag / f"{compression}_0.mcap", "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) > 1  # a small chunk size closes several
    assert {c.compression for c in chunks} == {"" if compression == "none" else compression}
    assert [(m.topic, m.log_time, m.data) for m in read_messages(bag, strict=True)] == written
    assert info(bag).compression == (compression,)
    with AnyReader([bag]) as reader:
        assert reader.message_count == len(written)


def test_custom_messages_round_trip(tmp_path):
    from piano_interfaces.msg import GoalWindow, KeyboardState

    goal = GoalWindow(episode=2, step=5, lookahead=1, keys=[True] * 176, sustain=[False, True])
    goal.piece = "twinkle"
    state = KeyboardState(episode=2, step=5, sustain_state=0.5, sustain_activation=True)
    state.key_activation[39] = True
    bag = tmp_path / "custom"
    with BagWriter(bag) as writer:
        for topic, message in (("/piano/goal", goal), ("/piano/keyboard", state)):
            name = f"piano_interfaces/msg/{type(message).__name__}"
            writer.add_topic(topic, name)
            writer.write(topic, cdr_bytes(message), T0)
    with AnyReader([bag]) as reader:
        decoded = {c.topic: reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()}
    assert decoded["/piano/goal"].piece == "twinkle"
    assert list(decoded["/piano/goal"].sustain) == [False, True]
    assert decoded["/piano/keyboard"].key_activation[39]
    with open(bag / "custom_0.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        steps = [d.step for *_, d in reader.iter_decoded_messages()]
    assert steps == [5, 5]


def test_chunks_are_flushed_by_time_while_the_bag_is_open(tmp_path):
    now = [0.0]
    bag = tmp_path / "live"
    writer = BagWriter(bag, flush_interval=1.0, clock=lambda: now[0])
    writer.add_topic("/piano/text", "std_msgs/msg/String")

    def readable() -> int:
        with pytest.warns(BagDamagedWarning, match="without the MCAP footer"):
            return len(list(read_messages(bag)))

    writer.write("/piano/text", serialize_message(String(data="a")), T0)
    now[0] = 0.5
    writer.write("/piano/text", serialize_message(String(data="b")), T0 + 1)
    assert readable() == 0
    now[0] = 1.0
    writer.write("/piano/text", serialize_message(String(data="c")), T0 + 2)
    assert readable() == 3
    writer.write("/piano/text", serialize_message(String(data="d")), T0 + 3)
    now[0] = 1.9
    writer.flush_if_due()
    assert readable() == 3
    now[0] = 2.0
    writer.flush_if_due()  # what a recorder's timer does when no message comes
    assert readable() == 4
    writer.close()
    assert len(list(read_messages(bag, strict=True))) == 4


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(BagError, match="compression must be one of"):
        BagWriter(tmp_path / "a", compression="gzip")
    with BagWriter(tmp_path / "b") as writer:
        writer.add_topic("/x", "std_msgs/msg/String")
        with pytest.raises(BagError, match="already added"):
            writer.add_topic("/x", "std_msgs/msg/Int32")
        with pytest.raises(BagError, match="was not added"):
            writer.write("/y", serialize_message(String()), T0)
        with pytest.raises(BagError, match="not CDR"):
            writer.write("/x", b"\x07\x07\x00\x00abc", T0)
        with pytest.raises(MessageDefinitionError, match="invalid message type name"):
            writer.add_topic("/z", "String")
        with pytest.raises(MessageDefinitionError, match="not on AMENT_PREFIX_PATH"):
            writer.add_topic("/z", "no_such_msgs/msg/Thing")
        with pytest.raises(BagError, match="strings to strings"):
            writer.add_metadata("run_config", {"seed": 3})
        with pytest.raises(BagError, match="reserved"):
            writer.add_metadata("rosbag2", {})
        with pytest.raises(BagError, match="QoS reliability must be one of"):
            QosProfile(reliability="sometimes")
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "b")
    with pytest.raises(BagError, match="is closed"):
        writer.write("/x", serialize_message(String()), T0)


def test_idl_is_the_fallback_when_a_msg_file_is_missing(tmp_path, monkeypatch):
    prefix = tmp_path / "prefix"
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / "idl_only_msgs").touch()
    msg_dir = prefix / "share" / "idl_only_msgs" / "msg"
    msg_dir.mkdir(parents=True)
    idl = (
        '#include "std_msgs/msg/Header.idl"\n'
        "module idl_only_msgs { module msg {\n"
        "  struct Thing { std_msgs::msg::Header header; };\n"
        "}; };\n"
    )
    (msg_dir / "Thing.idl").write_text(idl)
    monkeypatch.setenv(
        "AMENT_PREFIX_PATH", f"{prefix}{os.pathsep}{os.environ['AMENT_PREFIX_PATH']}"
    )
    schema = message_schema("idl_only_msgs/Thing")
    assert schema.encoding == "ros2idl"
    header_idl = (Path(get_package_share_directory("std_msgs")) / "msg" / "Header.idl").read_text()
    assert schema.text.startswith(
        "=" * 80 + "\nIDL: idl_only_msgs/msg/Thing\n" + idl + RULE + "IDL: std_msgs/msg/Header\n"
    )
    assert header_idl in schema.text
    assert "IDL: builtin_interfaces/msg/Time\n" in schema.text

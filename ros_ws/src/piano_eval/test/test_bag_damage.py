"""Truncated and corrupt bags: the readable prefix, a clear report, recover and info."""

import hashlib
import shutil
import warnings

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import Int32, String

from piano_eval import info_cli, recover_cli
from piano_eval.bag import (
    BagDamagedError,
    BagDamagedWarning,
    BagError,
    BagFormatError,
    BagWriter,
    QosProfile,
    info,
    read_messages,
    read_so_far,
    recover,
)

T0 = 1_800_000_000_000_000_000
COUNT = 12


@pytest.fixture
def numbered_bag(tmp_path):
    """A bag of 2 x COUNT messages, each in its own chunk; returns it and what was written."""
    bag, written = tmp_path / "numbered", []
    with BagWriter(bag, compression="none", flush_interval=0.0) as writer:
        writer.add_topic("/piano/text", "std_msgs/msg/String")
        writer.add_topic(
            "/piano/count", "std_msgs/msg/Int32", offered_qos_profiles=[QosProfile(depth=7)]
        )
        writer.add_metadata("run_config", {"piece": "scale"})
        for i in range(COUNT):
            for topic, message in (
                ("/piano/text", String(data=f"n{i}")),
                ("/piano/count", Int32(data=i)),
            ):
                data = serialize_message(message)
                writer.write(topic, data, T0 + i * 1000, sequence=i)
                written.append((topic, T0 + i * 1000, data))
    return bag, written


def chunk_ends(mcap_path) -> list[int]:
    with open(mcap_path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    return sorted(c.chunk_start_offset + c.chunk_length for c in chunks)


def truncated_copy(bag, size: int, tmp_path):
    """A new bag directory holding the first ``size`` bytes of the MCAP file (no metadata)."""
    cut = tmp_path / f"cut_{size}"
    cut.mkdir()
    data = (bag / "numbered_0.mcap").read_bytes()
    (cut / "cut_0.mcap").write_bytes(data[:size])
    return cut


def read_all(bag):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        messages = [(m.topic, m.log_time, m.data) for m in read_messages(bag)]
    damage = [w.message.damage for w in caught if issubclass(w.category, BagDamagedWarning)]
    return messages, damage


def test_every_truncation_yields_the_messages_of_the_complete_chunks(numbered_bag, tmp_path):
    bag, written = numbered_bag
    ends = chunk_ends(bag / "numbered_0.mcap")
    assert len(ends) == len(written)  # one message per chunk
    size = (bag / "numbered_0.mcap").stat().st_size
    for cut in [0, 5, 8, 30, *range(ends[0] - 3, ends[0] + 3), *range(100, size, 97), size - 1]:
        messages, damage = read_all(truncated_copy(bag, cut, tmp_path))
        complete = sum(end <= cut for end in ends)
        assert messages == written[:complete], cut
        assert len(damage) == 1 and damage[0].messages_read == complete
        assert damage[0].offset <= cut
        assert "truncated" in damage[0].reason or "magic" in damage[0].reason


def test_a_bag_being_recorded_reads_its_prefix_without_warning(numbered_bag, tmp_path):
    bag, written = numbered_bag
    recording = tmp_path / "recording"
    assert read_so_far(recording) == []  # the recorder has not created it yet
    recording.mkdir()
    assert read_so_far(recording) == []  # nor its first file
    cut = truncated_copy(bag, chunk_ends(bag / "numbered_0.mcap")[6] + 10, tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = read_so_far(cut, ["/piano/count"])
    assert [m.data for m in got] == [d for t, _, d in written[:7] if t == "/piano/count"]
    assert [m.data for m in read_so_far(bag)] == [data for _, _, data in written]


def test_strict_reading_raises_after_the_prefix(numbered_bag, tmp_path):
    bag, written = numbered_bag
    cut = truncated_copy(bag, chunk_ends(bag / "numbered_0.mcap")[4] + 10, tmp_path)
    got = []
    with pytest.raises(BagDamagedError, match="ends inside a record|record of .* bytes") as error:
        for message in read_messages(cut, strict=True):
            got.append(message.data)
    assert got == [data for _, _, data in written[:5]]
    assert error.value.damage.messages_read == 5


def test_a_corrupt_chunk_ends_the_prefix_with_a_crc_report(numbered_bag, tmp_path):
    bag, written = numbered_bag
    mcap_path = bag / "numbered_0.mcap"
    with open(mcap_path, "rb") as stream:
        third = sorted(
            make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )[2]
    data = bytearray(mcap_path.read_bytes())
    data[third.chunk_start_offset + third.chunk_length - 3] ^= 0xFF  # inside the message bytes
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "broken_0.mcap").write_bytes(data)
    messages, damage = read_all(broken)
    assert messages == written[:2]
    assert damage[0].reason == "chunk CRC mismatch"
    assert damage[0].offset == third.chunk_start_offset


def test_paths_that_are_not_bags_are_rejected(tmp_path):
    with pytest.raises(BagFormatError, match="no such bag"):
        list(read_messages(tmp_path / "missing"))
    with pytest.raises(BagFormatError, match="holds no .mcap"):
        info(tmp_path)
    (tmp_path / "notes.mcap").write_text("not a bag at all")
    with pytest.raises(BagFormatError, match="not an MCAP file"):
        list(read_messages(tmp_path / "notes.mcap"))
    with open(tmp_path / "plain.mcap", "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="test")
        writer.finish()
    with pytest.raises(BagFormatError, match="not a ROS 2 bag"):
        info(tmp_path / "plain.mcap")


def test_recover_copies_the_prefix_and_leaves_the_original_alone(numbered_bag, tmp_path):
    bag, written = numbered_bag
    cut = truncated_copy(bag, chunk_ends(bag / "numbered_0.mcap")[6] + 1, tmp_path)
    before = hashlib.sha256((cut / "cut_0.mcap").read_bytes()).hexdigest()
    report = recover(cut, tmp_path / "recovered")
    assert sorted(p.name for p in cut.iterdir()) == ["cut_0.mcap"]
    assert hashlib.sha256((cut / "cut_0.mcap").read_bytes()).hexdigest() == before
    assert report.message_count == 7 and "truncated" in report.damage.reason
    assert [
        (m.topic, m.log_time, m.data) for m in read_messages(report.out, strict=True)
    ] == written[:7]
    with AnyReader([report.out]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            "/piano/text": 4,
            "/piano/count": 3,
        }
        count = next(c for c in reader.connections if c.topic == "/piano/count")
        assert count.ext.offered_qos_profiles[0].depth == 7
    summary = info(report.out)
    assert summary.damage is None and summary.metadata == {"run_config": {"piece": "scale"}}
    with pytest.raises(BagError, match="already exists"):
        recover(cut, report.out)
    with pytest.raises(BagError, match="lies inside"):
        recover(cut, cut / "inner")


def test_recover_command_writes_beside_the_bag(numbered_bag, tmp_path, capsys):
    bag, _ = numbered_bag
    cut = truncated_copy(bag, 400, tmp_path)
    assert recover_cli.main([str(cut)]) == 0
    assert "recovered" in capsys.readouterr().out
    assert (tmp_path / "cut_400_recovered" / "metadata.yaml").is_file()
    assert recover_cli.main([str(tmp_path / "nothing")]) == 1


def test_info_describes_intact_and_damaged_bags(numbered_bag, tmp_path, capsys):
    bag, written = numbered_bag
    summary = info(bag)
    assert summary.message_count == 2 * COUNT
    assert summary.duration == (COUNT - 1) * 1000
    assert [(t.name, t.type, t.message_count) for t in summary.topics] == [
        ("/piano/text", "std_msgs/msg/String", COUNT),
        ("/piano/count", "std_msgs/msg/Int32", COUNT),
    ]
    lines = str(summary).splitlines()
    assert lines[1] == "Files:             numbered_0.mcap"
    assert lines[4] == "ROS Distro:        jazzy"
    assert lines[5] == "Duration:          0.000011000s"
    assert lines[6].endswith(" (1800000000.000000000)")
    assert lines[8] == f"Messages:          {2 * COUNT}"
    assert lines[9] == (
        "Topic information: Topic: /piano/text | Type: std_msgs/msg/String | Count: 12 | "
        "Serialization Format: cdr"
    )
    assert lines[10].startswith(" " * 19 + "Topic: /piano/count")
    assert "run_config: piece=scale" in str(summary)
    assert info_cli.main([str(bag)]) == 0
    assert capsys.readouterr().out == str(summary)

    cut = truncated_copy(bag, chunk_ends(bag / "numbered_0.mcap")[2], tmp_path)
    damaged = info(cut)
    assert damaged.message_count == 3 and damaged.damage is not None
    assert "Damage:            " + str(damaged.damage) in str(damaged)
    assert info_cli.main([str(cut)]) == 2
    shutil.rmtree(cut)
    assert info_cli.main([str(cut)]) == 1

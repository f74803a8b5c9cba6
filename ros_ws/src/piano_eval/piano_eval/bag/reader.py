"""Reads rosbag2 MCAP bags record by record, tolerating truncated and corrupt files.

Each file is read front to back with its own record framing: every record must fit in the
file and parse, every chunk must decompress and match its CRC. The first record that does
not ends the readable prefix; what was before it is returned and the damage is reported
(:class:`~piano_eval.bag.BagDamage`), either as a :class:`~piano_eval.bag.BagDamagedWarning`
or, when reading strictly, as a :class:`~piano_eval.bag.BagDamagedError` after the prefix.
"""

import io
import os
import struct
import time
import warnings
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import lz4.frame
import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema

from . import layout
from .errors import BagDamage, BagDamagedError, BagDamagedWarning, BagFormatError

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_DECOMPRESS = {
    "": lambda data, size: data,
    "zstd": lambda data, size: zstandard.ZstdDecompressor().decompress(data, size),
    "lz4": lambda data, size: lz4.frame.decompress(data),
}
_PARSE_ERRORS = (McapError, struct.error, ValueError, UnicodeDecodeError, RuntimeError, KeyError)


class BagMessage(NamedTuple):
    """One recorded message: topic, full type name, log (receive) time in ns, CDR bytes."""

    topic: str
    type: str
    log_time: int
    data: bytes


class _Damaged(Exception):
    def __init__(self, offset: int, reason: str):
        super().__init__(reason)
        self.offset = offset
        self.reason = reason


class McapScan:
    """One pass over one MCAP file of a bag, stopping at the first damaged record.

    Iterating :meth:`records` yields the Channel, Message and Metadata records of the data
    section in file order, with the schemas collected in :attr:`schemas`; afterwards
    :attr:`damage` says what, if anything, ended the readable prefix.

    Args:
        path: the MCAP file.
    """

    def __init__(self, path: Path):
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.compressions: set[str] = set()
        self.damage: BagDamage | None = None
        self.messages_read = 0

    def records(self) -> Iterator[Channel | Message | Metadata]:
        """Yields the data section's channels, messages and metadata records in order.

        Raises:
            BagFormatError: if the file is not an MCAP file or not of the ``ros2`` profile.
        """
        with open(self.path, "rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            try:
                yield from self._records(stream, size)
            except _Damaged as damaged:
                self.damage = BagDamage(
                    str(self.path), damaged.offset, damaged.reason, self.messages_read
                )

    def _records(self, stream, size: int) -> Iterator[Channel | Message | Metadata]:
        magic = stream.read(len(MAGIC))
        if magic != MAGIC:
            if MAGIC.startswith(magic):
                raise _Damaged(0, "file ends inside the MCAP magic")
            raise BagFormatError(f"{self.path}: not an MCAP file")
        offset, in_data_section = len(MAGIC), True
        while True:
            opcode, body = self._read_record(stream, offset, size)
            try:
                records = self._parse(opcode, body, offset)
            except _PARSE_ERRORS as error:
                raise _Damaged(offset, f"corrupt {_opcode_name(opcode)} record ({error})")
            offset += _RECORD_HEAD.size + len(body)
            if opcode == Opcode.FOOTER:
                if stream.read(len(MAGIC)) != MAGIC:
                    raise _Damaged(offset, "file ends without the closing MCAP magic")
                return
            if opcode == Opcode.DATA_END:
                in_data_section = False
            if in_data_section:
                for record in records:
                    if isinstance(record, Message):
                        self.messages_read += 1
                    yield record

    def _read_record(self, stream, offset: int, size: int) -> tuple[int, bytes]:
        head = stream.read(_RECORD_HEAD.size)
        if not head:
            raise _Damaged(offset, "file ends without the MCAP footer (truncated)")
        if len(head) < _RECORD_HEAD.size:
            raise _Damaged(offset, "file ends inside a record header (truncated)")
        opcode, length = _RECORD_HEAD.unpack(head)
        left = size - offset - _RECORD_HEAD.size
        if length > left:
            raise _Damaged(
                offset,
                f"{_opcode_name(opcode)} record of {length} bytes with {left} left (truncated)",
            )
        return opcode, stream.read(length)

    def _parse(self, opcode: int, body: bytes, offset: int) -> list[Channel | Message | Metadata]:
        """The records a top-level record holds (a chunk's are checked all at once)."""
        if opcode == Opcode.HEADER:
            header = Header.read(_stream(body))
            if header.profile != layout.PROFILE:
                raise BagFormatError(
                    f"{self.path}: MCAP profile is {header.profile!r}, not a ROS 2 bag"
                )
            return []
        if opcode == Opcode.METADATA:
            return [Metadata.read(_stream(body))]
        if opcode == Opcode.CHUNK:
            return self._chunk_records(Chunk.read(_stream(body)), offset)
        return self._plain_record(opcode, body)

    def _chunk_records(self, chunk: Chunk, offset: int) -> list[Channel | Message]:
        decompress = _DECOMPRESS.get(chunk.compression)
        if decompress is None:
            raise _Damaged(offset, f"chunk compression {chunk.compression!r} is unknown")
        try:
            data = decompress(chunk.data, chunk.uncompressed_size)
        except (zstandard.ZstdError, RuntimeError, ValueError) as error:
            raise _Damaged(offset, f"chunk does not decompress ({error})") from None
        if len(data) != chunk.uncompressed_size:
            raise _Damaged(offset, "chunk size does not match its header")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise _Damaged(offset, "chunk CRC mismatch")
        self.compressions.add(chunk.compression or "none")
        records, position = [], 0
        while position < len(data):
            if position + _RECORD_HEAD.size > len(data):
                raise _Damaged(offset, "chunk ends inside a record header")
            opcode, length = _RECORD_HEAD.unpack_from(data, position)
            position += _RECORD_HEAD.size
            if position + length > len(data):
                raise _Damaged(offset, "chunk ends inside a record")
            records += self._plain_record(opcode, data[position : position + length])
            position += length
        return records

    def _plain_record(self, opcode: int, body: bytes) -> list[Channel | Message]:
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(_stream(body))
            self.schemas[schema.id] = schema
            return []
        if opcode == Opcode.CHANNEL:
            channel = Channel.read(_stream(body))
            self.channels[channel.id] = channel
            return [channel]
        if opcode == Opcode.MESSAGE:
            message = Message.read(_stream(body), len(body))
            if message.channel_id not in self.channels:
                raise ValueError(f"message on unknown channel {message.channel_id}")
            return [message]
        return []  # indexes, statistics, attachments and unknown records carry no data

    def type_of(self, channel: Channel) -> str:
        """The full type name (schema name) of a channel; empty if it has no schema."""
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema else ""


def read_messages(
    bag: str | os.PathLike, topics: Iterable[str] | None = None, *, strict: bool = False
) -> Iterator[BagMessage]:
    """Yields the messages of a bag in file (recording) order.

    A damaged bag yields its readable prefix, then warns with a
    :class:`~piano_eval.bag.BagDamagedWarning` (or raises a
    :class:`~piano_eval.bag.BagDamagedError` when ``strict``).

    Args:
        bag: a bag directory, or one of its ``.mcap`` files.
        topics: only these topics; all if None.
        strict: raise instead of warning when the bag is damaged.

    Raises:
        BagFormatError: if the path is not a ROS 2 MCAP bag.
        BagDamagedError: in strict mode, after the readable prefix of a damaged bag.
    """
    wanted = None if topics is None else set(topics)
    for path in layout.bag_files(bag):
        scan = McapScan(path)
        for record in scan.records():
            if not isinstance(record, Message):
                continue
            channel = scan.channels[record.channel_id]
            if wanted is None or channel.topic in wanted:
                yield BagMessage(
                    channel.topic, scan.type_of(channel), record.log_time, record.data
                )
        if scan.damage is not None:
            if strict:
                raise BagDamagedError(scan.damage)
            warnings.warn(BagDamagedWarning(scan.damage), stacklevel=2)
            return


def read_so_far(bag: str | os.PathLike, topics: Iterable[str] | None = None) -> list[BagMessage]:
    """The messages of a bag that may still be being recorded, in file (recording) order.

    None until the recorder has created the bag's first MCAP file; then its readable prefix,
    without warning that the file ends early (an open recording's last chunk is unfinished,
    not damaged).

    Args:
        bag: a bag directory, or one of its ``.mcap`` files.
        topics: only these topics; all if None.
    """
    path = Path(bag)
    if not (path.is_file() or any(path.glob("*.mcap"))):
        return []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagDamagedWarning)
        return list(read_messages(path, topics))


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds, found by reading all of it (so it also describes damaged bags).

    Attributes:
        path: the bag as given.
        files: its MCAP files.
        size: their total size in bytes.
        ros_distro: from the last ``rosbag2`` metadata record (empty if unknown).
        start: earliest log time in ns (None without messages).
        end: latest log time in ns (None without messages).
        topics: every topic with its type, QoS, hash and readable message count.
        metadata: the MCAP metadata records other than ``rosbag2``, by name.
        compression: the chunk compressions used (``zstd``, ``lz4``, ``none``).
        damage: what ended the readable prefix, None if the bag is intact.
    """

    path: Path
    files: tuple[Path, ...]
    size: int
    ros_distro: str
    start: int | None
    end: int | None
    topics: tuple[layout.TopicInfo, ...]
    metadata: dict[str, dict[str, str]]
    compression: tuple[str, ...]
    damage: BagDamage | None

    @property
    def message_count(self) -> int:
        """Readable messages on all topics."""
        return sum(topic.message_count for topic in self.topics)

    @property
    def duration(self) -> int:
        """End minus start in ns (0 without messages)."""
        return 0 if self.start is None else self.end - self.start

    def __str__(self) -> str:
        """The summary in the layout of ``ros2 bag info``, with the metadata and damage."""
        indent = " " * 19
        names = [path.name for path in self.files]
        lines = [
            "",
            "Files:             " + f"\n{indent}".join(names),
            "Bag size:          " + _format_size(self.size),
            "Storage id:        " + layout.STORAGE_ID,
            "ROS Distro:        " + (self.ros_distro or "unknown"),
            "Duration:          " + _format_seconds(self.duration) + "s",
            "Start:             " + _format_time(self.start),
            "End:               " + _format_time(self.end),
            "Messages:          " + str(self.message_count),
            "Topic information: "
            + f"\n{indent}".join(
                f"Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
                f"Serialization Format: {t.serialization_format}"
                for t in self.topics
            ),
        ]
        if self.metadata:
            lines.append(
                "Metadata:          "
                + f"\n{indent}".join(
                    f"{name}: " + ", ".join(f"{k}={v}" for k, v in values.items())
                    for name, values in self.metadata.items()
                )
            )
        lines.append("Damage:            " + (str(self.damage) if self.damage else "none"))
        return "\n".join(lines) + "\n"


def info(bag: str | os.PathLike) -> BagInfo:
    """Reads a whole bag and summarizes it (``str()`` of the result prints like ``ros2 bag info``).

    Raises:
        BagFormatError: if the path is not a ROS 2 MCAP bag.
    """
    files = layout.bag_files(bag)
    topics: dict[str, layout.TopicInfo] = {}
    counts: dict[str, int] = {}
    metadata: dict[str, dict[str, str]] = {}
    ros_distro, start, end, damage, compressions = "", None, None, None, set()
    for path in files:
        scan = McapScan(path)
        for record in scan.records():
            if isinstance(record, Channel) and record.topic not in topics:
                topics[record.topic] = _topic_info(scan, record)
                counts[record.topic] = 0
            elif isinstance(record, Message):
                counts[scan.channels[record.channel_id].topic] += 1
                start = record.log_time if start is None else min(start, record.log_time)
                end = record.log_time if end is None else max(end, record.log_time)
            elif isinstance(record, Metadata) and record.name == layout.METADATA_RECORD:
                ros_distro = _ros_distro(record) or ros_distro
            elif isinstance(record, Metadata):
                metadata[record.name] = record.metadata
        compressions |= scan.compressions
        if scan.damage is not None:
            damage = scan.damage
            break
    return BagInfo(
        path=Path(bag),
        files=tuple(files),
        size=sum(path.stat().st_size for path in files),
        ros_distro=ros_distro,
        start=start,
        end=end,
        topics=tuple(
            layout.TopicInfo(**{**vars(topic), "message_count": counts[name]})
            for name, topic in topics.items()
        ),
        metadata=metadata,
        compression=tuple(sorted(compressions)),
        damage=damage,
    )


def _topic_info(scan: McapScan, channel: Channel) -> layout.TopicInfo:
    return layout.TopicInfo(
        channel.topic,
        scan.type_of(channel),
        channel.message_encoding,
        channel.metadata.get("offered_qos_profiles", "[]\n"),
        channel.metadata.get("topic_type_hash", ""),
    )


def _ros_distro(record: Metadata) -> str:
    # Older rosbag2 versions kept the distro as its own key of the record.
    try:
        serialized = yaml.safe_load(record.metadata.get("serialized_metadata", "")) or {}
    except yaml.YAMLError:
        serialized = {}
    return str(serialized.get("ros_distro") or record.metadata.get("ROS_DISTRO", ""))


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode 0x{opcode:02x}"


def _format_size(size: int) -> str:
    value, unit = float(size), 0
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    while value >= 1024 and unit < len(units) - 1:
        value /= 1024
        unit += 1
    return f"{value:.0f} B" if unit == 0 else f"{value:.1f} {units[unit]}"


def _format_seconds(nanoseconds: int) -> str:
    seconds, rest = divmod(nanoseconds, 1_000_000_000)
    return f"{seconds}.{rest:09d}"


def _format_time(nanoseconds: int | None) -> str:
    if nanoseconds is None:
        return "-"
    seconds = nanoseconds // 1_000_000_000
    local = time.strftime("%b %e %Y %H:%M:%S", time.localtime(seconds))
    fraction = _format_seconds(nanoseconds).split(".")[1]
    return f"{local}.{fraction} ({_format_seconds(nanoseconds)})"

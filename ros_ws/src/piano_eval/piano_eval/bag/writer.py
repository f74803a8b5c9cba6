"""Writes rosbag2-compatible MCAP bags from CDR bytes."""

import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import yaml
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from . import layout
from .errors import BagError
from .msgdef import MessageSchema, full_type_name, message_schema, type_hash
from .qos import QosProfile, qos_profiles_to_yaml

COMPRESSIONS = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
CHUNK_SIZE = 768 * 1024
"""rosbag2's MCAP chunk size."""
MESSAGE_ENCODING = "cdr"
LIBRARY = f"piano_eval; {LIBRARY_IDENTIFIER}"


class BagWriter:
    """Writes a bag directory ``<path>/`` with ``<name>_0.mcap`` and ``metadata.yaml``.

    The MCAP file follows rosbag2's layout (profile ``ros2``, one ``ros2msg`` schema per type,
    one ``cdr`` channel per topic with ``offered_qos_profiles`` and ``topic_type_hash``, the
    ``rosbag2`` metadata record at open and at close). Chunks are closed when full and at
    least every ``flush_interval`` seconds, and each closed chunk is handed to the operating
    system, so a killed writer leaves a file whose flushed prefix is readable (see
    :func:`piano_eval.bag.recover`). Not thread-safe: call it from one thread.

    Args:
        path: the bag directory to create; it must not exist.
        compression: chunk compression, ``zstd``, ``lz4`` or ``none``.
        chunk_size: uncompressed bytes after which a chunk is closed.
        flush_interval: seconds after which a chunk holding messages is closed.
        clock: monotonic clock in seconds that times the flushes.

    Raises:
        BagError: if the directory exists or the compression is unknown.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        compression: str = "zstd",
        chunk_size: int = CHUNK_SIZE,
        flush_interval: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        if compression not in COMPRESSIONS:
            raise BagError(
                f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}"
            )
        self.path = Path(path)
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagError(f"{self.path} already exists; choose a new bag directory") from None
        self.mcap_path = self.path / layout.mcap_file_name(self.path)
        self._stream = open(self.mcap_path, "xb")
        self._mcap = Writer(
            self._stream, chunk_size=chunk_size, compression=COMPRESSIONS[compression]
        )
        self._flush_interval = flush_interval
        self._clock = clock
        self._ros_distro = os.environ.get("ROS_DISTRO", "")
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, layout.TopicInfo] = {}  # message counts in _counts
        self._counts: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._oldest_unflushed: float | None = None
        self._closed = False
        self._mcap.start(profile=layout.PROFILE, library=LIBRARY)
        self._write_bag_metadata()
        self.flush()

    @property
    def flush_interval(self) -> float:
        """Seconds after which a chunk holding messages is closed."""
        return self._flush_interval

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(self._counts.values())

    @property
    def topics(self) -> list[layout.TopicInfo]:
        """The topics added so far, with their message counts."""
        return [
            replace(info, message_count=self._counts[name]) for name, info in self._topics.items()
        ]

    def add_topic(
        self,
        topic: str,
        type_name: str,
        *,
        offered_qos_profiles: Sequence[QosProfile] | str = (QosProfile(),),
        schema: MessageSchema | None = None,
        topic_type_hash: str | None = None,
    ) -> None:
        """Adds a topic (an MCAP channel, and its type's schema if new).

        Args:
            topic: the topic name.
            type_name: ``pkg/msg/Type`` (or ``pkg/Type``).
            offered_qos_profiles: the QoS profiles its publishers offer, or their YAML list
                as another bag stores it (kept as is).
            schema: the schema to embed; by default the installed definition
                (:func:`piano_eval.bag.message_schema`).
            topic_type_hash: the type hash; by default from the installed ``.json``, or empty
                when the schema is given.

        Raises:
            BagError: if the topic exists, or the type's definition cannot be found
                (:class:`~piano_eval.bag.MessageDefinitionError`).
        """
        self._check_open()
        if topic in self._topics:
            raise BagError(f"topic {topic} was already added (as {self._topics[topic].type})")
        if isinstance(offered_qos_profiles, str):
            if not isinstance(_load_yaml(offered_qos_profiles), list):
                raise BagError(f"offered_qos_profiles of {topic} is not a YAML list")
        else:
            offered_qos_profiles = qos_profiles_to_yaml(offered_qos_profiles)
        full_name = full_type_name(type_name)
        if topic_type_hash is None:
            topic_type_hash = "" if schema else type_hash(full_name)
        if full_name not in self._schemas:
            schema = schema or message_schema(full_name)
            self._schemas[full_name] = self._mcap.register_schema(
                full_name, schema.encoding, schema.text.encode("utf-8")
            )
        info = layout.TopicInfo(
            topic, full_name, MESSAGE_ENCODING, offered_qos_profiles, topic_type_hash
        )
        self._channels[topic] = self._mcap.register_channel(
            topic,
            MESSAGE_ENCODING,
            self._schemas[full_name],
            {
                "offered_qos_profiles": info.offered_qos_profiles,
                "topic_type_hash": info.type_hash,
            },
        )
        self._topics[topic] = info
        self._counts[topic] = info.message_count

    def write(
        self,
        topic: str,
        data: bytes,
        log_time: int,
        publish_time: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Writes one message.

        Args:
            topic: a topic added with :meth:`add_topic`.
            data: the exact CDR bytes, encapsulation header included, as a raw subscription
                delivers them (``serialize_message`` may pad a message beyond its length).
            log_time: the receive time in ns since the epoch.
            publish_time: the send time in ns; the log time if not given.
            sequence: the publisher's sequence number (uint32), 0 if unknown.

        Raises:
            BagError: if the topic is unknown or the bytes are not CDR.
        """
        self._check_open()
        channel = self._channels.get(topic)
        if channel is None:
            raise BagError(f"topic {topic} was not added to the bag")
        if len(data) < 4 or data[0] != 0 or data[1] > 1:
            raise BagError(f"message on {topic} is not CDR (header {bytes(data[:4])!r})")
        self._mcap.add_message(
            channel,
            log_time=log_time,
            data=bytes(data),
            publish_time=log_time if publish_time is None else publish_time,
            sequence=sequence,
        )
        self._counts[topic] += 1
        self._start = log_time if self._start is None else min(self._start, log_time)
        self._end = log_time if self._end is None else max(self._end, log_time)
        if self._oldest_unflushed is None:
            self._oldest_unflushed = self._clock()
        self.flush_if_due()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Adds an MCAP metadata record (e.g. the run configuration).

        Raises:
            BagError: if a key or value is not a string, or the name is reserved.
        """
        self._check_open()
        if name == layout.METADATA_RECORD:
            raise BagError(f"metadata name {name!r} is reserved for rosbag2")
        bad = [k for k, v in data.items() if not (isinstance(k, str) and isinstance(v, str))]
        if bad:
            raise BagError(f"metadata {name!r} must map strings to strings; check {bad[0]!r}")
        self._mcap.add_metadata(name, dict(data))
        self._stream.flush()

    def flush_if_due(self) -> None:
        """Closes the current chunk if it holds messages older than the flush interval."""
        oldest = self._oldest_unflushed
        if oldest is not None and self._clock() - oldest >= self._flush_interval:
            self.flush()

    def flush(self) -> None:
        """Closes the current chunk and hands everything written to the operating system."""
        self._check_open()
        self._mcap.flush()
        self._oldest_unflushed = None

    def close(self) -> None:
        """Writes the final metadata, the MCAP summary and ``metadata.yaml``. Idempotent."""
        if self._closed:
            return
        self._mcap.flush()
        self._write_bag_metadata()
        self._mcap.finish()
        self._stream.close()
        self._closed = True
        layout.write_metadata_yaml(self.path, self._bag_metadata())

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"bag {self.path} is closed")

    def _bag_metadata(self) -> dict:
        return layout.bag_metadata(
            [self.mcap_path.name],
            self.topics,
            self._start,
            self._end,
            self._ros_distro,
        )

    def _write_bag_metadata(self) -> None:
        self._mcap.add_metadata(
            layout.METADATA_RECORD,
            {"serialized_metadata": layout.serialize_metadata(self._bag_metadata())},
        )


def _load_yaml(text: str):
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return None

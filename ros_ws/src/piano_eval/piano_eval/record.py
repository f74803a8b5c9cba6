"""``record``: records live topics into a rosbag2-compatible MCAP bag, as ``ros2 bag record``.

By default it records ``/clock``, ``/parameter_events`` and every topic under the ``/piano``
namespace, subscribing to topics as they appear (the graph is polled), and stores the
parameters of every node it sees (read through their parameter services) as MCAP metadata.
Subscriptions are raw, so the recorded bytes are exactly those on the wire, and take the DDS
receive time as log time and the source time as publish time. The recorder takes what has
arrived every few milliseconds in one go instead of waking for each message (a lockstep graph
sends several messages per step, and a wakeup through the executor costs more than writing a
message), and writes it in order of arrival. SIGINT or SIGTERM close the bag cleanly; even
after SIGKILL everything up to the last flushed chunk (at most about a second old) stays
readable.
"""

import argparse
import json
import signal
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from piano_eval.bag import COMPRESSIONS, BagError, BagWriter
from piano_eval.bag_ros import matching_qos, message_class, offered_profile
from piano_eval.parameters_ros import ParameterReader
from piano_graph.topics import DEFAULT_NAMESPACE

RUN_METADATA = "run_config"
GRAPH_METADATA = "graph"
PARAMETERS_METADATA = "parameters"
PARAMETER_EVENTS = "/parameter_events"
SUBSCRIPTION_DEPTH = 1000  # messages a subscription holds between two takes
TAKE_INTERVAL_S = 0.01


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The command line, with the flag names of ``ros2 bag record``; its arguments go into
    ``parser`` if given (the ``ros2`` stand-in's ``bag record``)."""
    if parser is None:
        parser = argparse.ArgumentParser(prog="record", description=__doc__.splitlines()[0])
    parser.add_argument("topics", nargs="*", help="topics to record (default: see --namespace)")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic")
    parser.add_argument(
        "--namespace",
        default=DEFAULT_NAMESPACE,
        help="without topics or --all: record /clock, /parameter_events and the topics under "
        "this namespace",
    )
    parser.add_argument("-o", "--output", help="bag directory (default: rosbag2_<time>)")
    parser.add_argument(
        "--compression-format", choices=sorted(COMPRESSIONS), default="zstd", help="chunks"
    )
    parser.add_argument(
        "-p",
        "--polling-interval",
        type=int,
        default=100,
        help="ms between looks at the graph for new topics",
    )
    parser.add_argument(
        "--flush-interval", type=float, default=1.0, help="s after which a chunk is written"
    )
    parser.add_argument(
        "--metadata",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"run configuration stored in the MCAP metadata record {RUN_METADATA!r}",
    )
    return parser


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The options and topics of ``argv`` (no program name, no ROS arguments), options before,
    between or after the topics.

    Exits with code 2 on an unknown option, and on an option after ``--``: intermixed parsing
    would take it as an option all the same, while ``--`` asks for it to be a topic.
    """
    parser = build_parser()
    after_separator = argv[argv.index("--") + 1 :] if "--" in argv else []
    option = next((arg for arg in after_separator if arg.startswith("-")), None)
    if option is not None:
        parser.error(f"options may not follow '--' (got {option!r}); leave the '--' out")
    return parser.parse_intermixed_args(argv)


class Recorder(Node):
    """Subscribes to the selected topics as they appear and writes what arrives.

    The node is never spun: :meth:`run` polls the graph and takes the subscriptions' messages
    itself, so no executor wakes up per message.

    Args:
        writer: the open bag.
        wants: tells whether a topic is to be recorded.
        context: the rclpy context; the default one if None.
    """

    def __init__(self, writer: BagWriter, wants, context=None):
        super().__init__("recorder", context=context, start_parameter_services=False)
        self.writer = writer
        self._wants = wants
        self._publishers_of: dict[str, set[str]] = {}
        self._skipped_topics: set[str] = set()
        self._seen_nodes: set[str] = set()
        self._recorded: list[tuple[str, object]] = []
        self._heard: set[str] = set()  # the recorded topics a message has come from
        self._held: list[tuple[int, int, str, bytes, int]] = []  # taken, not yet written
        self.parameters = ParameterReader(self.context)
        self.discover()

    def run(self, polling_interval: float) -> None:
        """Records until the context shuts down (SIGTERM) or SIGINT raises KeyboardInterrupt."""
        next_look = time.monotonic() + polling_interval
        while rclpy.ok(context=self.context):
            time.sleep(TAKE_INTERVAL_S)
            try:
                self.take()
                if time.monotonic() >= next_look:
                    self.discover()
                    self.parameters.poll()
                    next_look = time.monotonic() + polling_interval
            except Exception:
                # A SIGTERM shuts the context down at once, also in the middle of a look at
                # the graph, whose rcl calls then fail: that is the end, not an error.
                if rclpy.ok(context=self.context):
                    raise
                return
            self.writer.flush_if_due()

    def take(self, everything: bool = False) -> None:
        """Takes every message waiting in the subscriptions and writes, in order of arrival,
        those that arrived before this call began; later ones wait for the next call, since a
        subscription taken earlier in this call may yet receive older ones. ``everything``
        writes them all (the end)."""
        cutoff = time.time_ns()  # the DDS receive stamps are system time too
        for topic, subscription in self._recorded:
            # rclpy's executors take messages the same way (with the handle held).
            with subscription.handle:
                while taken := subscription.handle.take_message(subscription.msg_type, True):
                    data, info = taken
                    sequence = (info.get("publication_sequence_number") or 0) & 0xFFFFFFFF
                    self._held.append(
                        (info["received_timestamp"], info["source_timestamp"], topic, data,
                         sequence)
                    )  # fmt: skip
                    if topic not in self._heard:
                        self._heard.add(topic)
                        # what a graph waits for before it stops a late-found publisher:
                        # its kept history reaches a new subscription after discovery does
                        self.get_logger().info(f"first message on {topic}")
        self._held.sort(key=lambda held: held[0])
        ready = len(self._held) if everything else _count_before(self._held, cutoff)
        for log_time, publish_time, topic, data, sequence in self._held[:ready]:
            self.writer.write(topic, data, log_time, publish_time, sequence)
        del self._held[:ready]

    def parameters_metadata(self) -> dict[str, str]:
        """Each node read: its parameters as a JSON object."""
        return {
            node: json.dumps(values, sort_keys=True, default=str)
            for node, values in sorted(self.parameters.values.items())
        }

    def destroy_node(self) -> None:
        self.parameters.destroy()
        super().destroy_node()

    def graph_metadata(self) -> dict[str, str]:
        """The other nodes seen, and each recorded topic's type and publishing nodes."""
        metadata = {
            "nodes": ", ".join(sorted(self._seen_nodes - {self.get_fully_qualified_name()}))
        }
        for topic in self.writer.topics:
            publishers = ", ".join(sorted(self._publishers_of[topic.name])) or "unknown"
            metadata[topic.name] = f"{topic.type} from {publishers}"
        return metadata

    def discover(self) -> None:
        """Subscribes to the wanted topics that appeared since the last look."""
        for name, namespace in self.get_node_names_and_namespaces():
            if name.startswith("_"):
                continue  # a hidden node, such as this recorder's parameter reader
            node = _node_name(name, namespace)
            self._seen_nodes.add(node)
            if node != self.get_fully_qualified_name():
                self.parameters.watch(node)
        for topic, types in self.get_topic_names_and_types():
            if topic in self._publishers_of:
                self._note_publishers(topic, self.get_publishers_info_by_topic(topic))
                continue
            if topic in self._skipped_topics or not self._wants(topic):
                continue
            if len(types) != 1:
                self._skip(topic, f"it has {len(types)} types ({', '.join(types)})")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:  # the QoS to record comes from the publishers
                self._subscribe(topic, types[0], publishers)

    def _note_publishers(self, topic: str, publishers: list) -> None:
        # Hidden nodes are left out, and so are endpoints whose node discovery has not named
        # yet (it reports them as _NODE_NAME_UNKNOWN_).
        self._publishers_of.setdefault(topic, set()).update(
            _node_name(info.node_name, info.node_namespace)
            for info in publishers
            if not info.node_name.startswith("_")
        )

    def _subscribe(self, topic: str, type_name: str, publishers: list) -> None:
        offers = [info.qos_profile for info in publishers]
        try:
            message_type = message_class(type_name)
            self.writer.add_topic(
                topic,
                type_name,
                offered_qos_profiles=[offered_profile(qos) for qos in offers],
            )
        except BagError as error:
            self._skip(topic, str(error))
            return
        subscription = self.create_subscription(
            message_type, topic, _taken_by_the_recorder, _subscription_qos(offers), raw=True
        )
        self._recorded.append((topic, subscription))
        self._note_publishers(topic, publishers)
        self.get_logger().info(f"recording {topic} ({type_name})")

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped_topics.add(topic)
        self.get_logger().warning(f"not recording {topic}: {reason}")


def topic_filter(topics: list[str], record_all: bool, namespace: str):
    """The predicate choosing the topics to record."""
    if topics:
        chosen = {topic if topic.startswith("/") else "/" + topic for topic in topics}
        return chosen.__contains__
    if record_all:
        return lambda topic: True
    prefix = "/" + namespace.strip("/") + "/"
    return lambda topic: topic in ("/clock", PARAMETER_EVENTS) or topic.startswith(prefix)


def parse_metadata(pairs: list[str]) -> dict[str, str]:
    """``KEY=VALUE`` flags as a dict.

    Raises:
        ValueError: if a flag has no ``=`` or an empty key.
    """
    metadata = {}
    for pair in pairs:
        key, separator, value = pair.partition("=")
        if not separator or not key:
            raise ValueError(f"--metadata {pair!r} is not KEY=VALUE")
        metadata[key] = value
    return metadata


def main(argv=None) -> int:
    """Records until SIGINT or SIGTERM."""
    argv = ["record", *(sys.argv[1:] if argv is None else argv)]
    args = parse_args(remove_ros_args(argv)[1:])
    try:
        run_config = parse_metadata(args.metadata)
        output = args.output or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        writer = BagWriter(
            output, compression=args.compression_format, flush_interval=args.flush_interval
        )
    except (ValueError, BagError) as error:
        print(f"record: {error}", file=sys.stderr)
        return 1
    if run_config:
        writer.add_metadata(RUN_METADATA, run_config)
    rclpy.init(args=argv)
    recorder = None
    try:
        recorder = Recorder(writer, topic_filter(args.topics, args.all, args.namespace))
        recorder.run(args.polling_interval / 1000)
    except KeyboardInterrupt:
        pass
    finally:
        # A second Ctrl-C (or a SIGTERM after the SIGINT) must not cut the bag short.
        handlers = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
        if recorder is not None:
            recorder.take(everything=True)  # a shut-down context still gives what arrived
            writer.add_metadata(GRAPH_METADATA, recorder.graph_metadata())
            if recorder.parameters.values:
                writer.add_metadata(PARAMETERS_METADATA, recorder.parameters_metadata())
            recorder.destroy_node()
        writer.close()
        rclpy.try_shutdown()
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    print(f"record: wrote {writer.message_count} messages to {writer.path}", file=sys.stderr)
    return 0


def _count_before(held: list, cutoff: int) -> int:
    """How many of the (sorted) held messages arrived before ``cutoff``."""
    return next((i for i, message in enumerate(held) if message[0] >= cutoff), len(held))


def _taken_by_the_recorder(_message) -> None:
    raise AssertionError("the recorder's subscriptions are taken by Recorder.take, not spun")


def _node_name(name: str, namespace: str) -> str:
    return namespace.rstrip("/") + "/" + name


def _subscription_qos(offers: list):
    """Reliable / transient-local only when every publisher offers it (rosbag2's rule)."""
    return matching_qos(
        reliable=all(qos.reliability == ReliabilityPolicy.RELIABLE for qos in offers),
        transient_local=all(qos.durability == DurabilityPolicy.TRANSIENT_LOCAL for qos in offers),
        depth=SUBSCRIPTION_DEPTH,
    )


if __name__ == "__main__":
    sys.exit(main())

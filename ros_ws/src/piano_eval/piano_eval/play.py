"""``play``: republishes a bag with its recorded timing, as ``ros2 bag play``.

Each topic gets a publisher of its recorded type (with the recorded reliability and
durability) that sends the recorded CDR bytes unchanged. If the bag holds ``/clock`` it is
replayed like any topic; otherwise ``/clock`` (rosgraph_msgs/Clock) follows the recorded log
times, published just before the messages of each new time.
"""

import argparse
import sys
import time
import warnings

import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from piano_eval.bag import BagDamagedWarning, BagError, info, qos_profiles_from_yaml, read_messages
from piano_eval.bag_ros import matching_qos, message_class

CLOCK_TOPIC = "/clock"
PUBLISHER_DEPTH = 100
ACK_TIMEOUT_S = 2.0
_SLEEP_SLICE_S = 0.05  # longest sleep between checks for shutdown


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The command line, with the flag names of ``ros2 bag play``; its arguments go into
    ``parser`` if given (the ``ros2`` stand-in's ``bag play``)."""
    if parser is None:
        parser = argparse.ArgumentParser(prog="play", description=__doc__.splitlines()[0])
    parser.add_argument("bag", help="bag directory or .mcap file")
    parser.add_argument(
        "-r", "--rate", type=_positive_float, default=1.0, help="speed factor (default 1)"
    )
    parser.add_argument("-l", "--loop", action="store_true", help="play again and again")
    parser.add_argument("--topics", nargs="+", help="only these topics")
    parser.add_argument(
        "--no-clock", action="store_true", help="do not publish /clock from the log times"
    )
    parser.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds until every topic has a subscriber before playing",
    )
    return parser


class Player:
    """Publishers for the topics of a bag, and the paced replay.

    Args:
        node: the node that owns the publishers.
        bag: the bag to play.
        topics: the topics to play (None: all).
        publish_clock: publish /clock from the log times when the bag has no /clock.
    """

    def __init__(self, node, bag: str, topics: list[str] | None, publish_clock: bool):
        self.node = node
        self.bag = bag
        self.publishers = {}
        for topic in info(bag).topics:
            if topics is not None and topic.name not in topics:
                continue
            try:
                self.publishers[topic.name] = self._publisher(topic)
            except BagError as error:
                node.get_logger().warning(f"not playing {topic.name}: {error}")
        self.topics = list(self.publishers)
        self.damage = []  # what ended the readable part of the bag in the last play
        self.clock = None
        if publish_clock and CLOCK_TOPIC not in self.publishers:
            self.clock = node.create_publisher(Clock, CLOCK_TOPIC, matching_qos(True, False, 10))

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Waits until every topic has a subscriber; False if the timeout came first."""
        deadline = time.monotonic() + timeout
        while any(p.get_subscription_count() == 0 for p in self.publishers.values()):
            if time.monotonic() >= deadline or not rclpy.ok():
                return False
            time.sleep(0.01)
        return True

    def play_once(self, rate: float) -> int:
        """Publishes every message at its recorded time divided by ``rate``; returns the count.

        A damaged bag is played up to its first unreadable record; ``damage`` then says what
        ended it (empty when the bag was read entirely).
        """
        count, first_log, start, last_clock = 0, None, time.monotonic(), None
        with warnings.catch_warnings(record=True) as damage:
            warnings.simplefilter("always", BagDamagedWarning)
            for message in read_messages(self.bag, self.topics):
                if first_log is None:
                    first_log = message.log_time
                if not _sleep_until(start + (message.log_time - first_log) / 1e9 / rate):
                    break
                if self.clock is not None and message.log_time != last_clock:
                    self.clock.publish(Clock(clock=_ros_time(message.log_time)))
                    last_clock = message.log_time
                self.publishers[message.topic].publish(message.data)
                count += 1
        self.damage = [str(warning.message) for warning in damage]
        return count

    def wait_for_acks(self) -> None:
        """Gives reliable subscribers time to receive the last messages before exiting."""
        for publisher in [*self.publishers.values(), self.clock]:
            if publisher is not None:
                publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))

    def _publisher(self, topic):
        offers = qos_profiles_from_yaml(topic.offered_qos_profiles)
        qos = matching_qos(
            reliable=all(offer.reliability == "reliable" for offer in offers),
            transient_local=bool(offers)
            and all(offer.durability == "transient_local" for offer in offers),
            depth=PUBLISHER_DEPTH,
        )
        return self.node.create_publisher(message_class(topic.type), topic.name, qos)


def main(argv=None) -> int:
    """Plays a bag once, or until SIGINT / SIGTERM with ``--loop``."""
    argv = ["play", *(sys.argv[1:] if argv is None else argv)]
    args = build_parser().parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = rclpy.create_node("player", start_parameter_services=False)
    try:
        player = Player(node, args.bag, args.topics, not args.no_clock)
        if args.wait_for_subscribers > 0 and not player.wait_for_subscribers(
            args.wait_for_subscribers
        ):
            node.get_logger().warning("playing although some topics have no subscriber yet")
        while rclpy.ok():
            count = player.play_once(args.rate)
            node.get_logger().info(f"played {count} messages")
            if not args.loop:
                break
        player.wait_for_acks()
        if player.damage:  # exit status 2, as info and evaluate
            damage = "; ".join(player.damage)
            print(
                f"play: the bag is damaged, only its readable part was played: {damage}",
                file=sys.stderr,
            )
            return 2
    except BagError as error:
        print(f"play: {error}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _sleep_until(deadline: float) -> bool:
    """Sleeps until the monotonic ``deadline``; False if ROS was shut down meanwhile."""
    while rclpy.ok():
        left = deadline - time.monotonic()
        if left <= 0:
            return True
        time.sleep(min(left, _SLEEP_SLICE_S))
    return False


def _ros_time(nanoseconds: int) -> Time:
    seconds, rest = divmod(nanoseconds, 1_000_000_000)
    return Time(sec=seconds, nanosec=rest)


def _positive_float(text: str) -> float:
    value = float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


if __name__ == "__main__":
    sys.exit(main())

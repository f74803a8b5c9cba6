"""Test node run in its own process: node NAME in --namespace publishes std_msgs/String on
TOPIC (relative to the namespace unless absolute) at --rate Hz until SIGINT or SIGTERM.

It prints its full name and topic once both exist.
"""

import argparse
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("name")
    parser.add_argument("topic")
    parser.add_argument("--namespace", default="/")
    parser.add_argument("--rate", type=float, default=20.0)
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node(args.name, namespace=args.namespace)
    publisher = node.create_publisher(String, args.topic, 10)
    count = 0

    def publish():
        nonlocal count
        publisher.publish(String(data=f"{args.name} {count}"))
        count += 1

    node.create_timer(1.0 / args.rate, publish)
    print(f"{node.get_fully_qualified_name()} on {publisher.topic_name}", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

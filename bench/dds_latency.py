"""One-hop DDS latency between two processes for a KeyboardState at a fixed rate.

The publisher (this process) waits for the subscriber (a child process) to match, then publishes
KeyboardState messages paced on CLOCK_MONOTONIC, each stamped with its send time; the subscriber
measures send-to-callback latency (deserialisation included), the baseline of one lockstep hop.
It does so once per executor the subscriber spins: `single_threaded`, rclpy's default
SingleThreadedExecutor, which every node of the graph spins (``rclpy.spin``), so its figure is
the graph's hop; then `events`, rclpy's experimental EventsExecutor, which no node uses.

    python bench/dds_latency.py [--rate 500] [--seconds 5] [--json OUT]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def make_node(name):
    import rclpy

    rclpy.init()
    return rclpy.create_node(name)


def qos():
    from piano_graph.ros_graph import STEP_QOS

    return STEP_QOS


def make_executor(name):
    """The executor `name` of EXECUTORS."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    return {"single_threaded": SingleThreadedExecutor, "events": EventsExecutor}[name]()


EXECUTORS = ("single_threaded", "events")


def run_subscriber(expected, out_path, executor_name):
    import rclpy

    from piano_interfaces.msg import KeyboardState

    node = make_node("latency_sub")
    latencies_ns = []

    def on_message(msg):
        now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        latencies_ns.append(
            now - (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        )

    node.create_subscription(KeyboardState, "latency", on_message, qos())
    executor = make_executor(executor_name)
    executor.add_node(node)
    deadline = None
    while len(latencies_ns) < expected:
        executor.spin_once(timeout_sec=0.1)
        if latencies_ns and deadline is None:
            deadline = time.monotonic() + expected / 50 + 10  # generous: never hang forever
        if deadline and time.monotonic() > deadline:
            break
    with open(out_path, "w") as f:
        json.dump(latencies_ns, f)
    node.destroy_node()
    rclpy.try_shutdown()


def run_publisher(rate, seconds, executor_name):
    """Latency of `rate` messages/s for `seconds` to a subscriber spinning `executor_name`."""
    import rclpy

    from piano_interfaces.msg import KeyboardState

    count = int(rate * seconds)
    with tempfile.TemporaryDirectory() as tmp:
        out_path = os.path.join(tmp, "latencies.json")
        child = subprocess.Popen(
            [sys.executable, __file__, "--role", "sub", "--expected", str(count),
             "--out", out_path, "--executor", executor_name]
        )  # fmt: skip
        node = make_node("latency_pub")
        publisher = node.create_publisher(KeyboardState, "latency", qos())
        deadline = time.monotonic() + 30
        while publisher.get_subscription_count() == 0:
            if time.monotonic() > deadline or child.poll() is not None:
                raise SystemExit("dds_latency: the subscriber process never matched")
            time.sleep(0.01)
        time.sleep(0.5)  # let the reliable writer see the reader's acknowledgements settle
        msg = KeyboardState()
        msg.key_state = np.linspace(0, 1, 88, dtype=np.float32).tolist()
        period_ns = int(1e9 / rate)
        start = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        for i in range(count):
            target = start + i * period_ns
            while (now := time.clock_gettime_ns(time.CLOCK_MONOTONIC)) < target:
                if target - now > 200_000:
                    time.sleep((target - now - 150_000) / 1e9)
            msg.step = i
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(
                time.clock_gettime_ns(time.CLOCK_MONOTONIC), 1_000_000_000
            )
            publisher.publish(msg)
        child.wait(timeout=60)
        with open(out_path) as f:
            latencies_us = np.asarray(json.load(f), dtype=float) / 1000.0
        node.destroy_node()
        rclpy.try_shutdown()
    return {
        "mean_us": float(latencies_us.mean()) if latencies_us.size else float("nan"),
        "p50_us": float(np.percentile(latencies_us, 50)) if latencies_us.size else float("nan"),
        "p99_us": float(np.percentile(latencies_us, 99)) if latencies_us.size else float("nan"),
        "received": int(latencies_us.size),
        "sent": count,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=500.0, help="messages per second")
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--role", choices=["pub", "sub"], default="pub", help=argparse.SUPPRESS)
    parser.add_argument("--expected", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--executor", choices=EXECUTORS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "sub":
        run_subscriber(args.expected, args.out, args.executor)
        return
    result = {"rate_hz": args.rate, "seconds": args.seconds, "executors": {}}
    for name in EXECUTORS:
        figures = run_publisher(args.rate, args.seconds, name)
        result["executors"][name] = figures
        print(
            f"KeyboardState at {args.rate:.0f} Hz for {args.seconds:.0f} s, subscriber spinning "
            f"{name}: received {figures['received']}/{figures['sent']}, "
            f"mean {figures['mean_us']:.0f} us, p50 {figures['p50_us']:.0f} us, "
            f"p99 {figures['p99_us']:.0f} us"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()

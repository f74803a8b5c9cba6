"""One performance through the graph of ``performance.launch.yaml``, in child processes.

``./scripts/play`` and the expert's demonstration recorder run the same graph this way: the
recorder first (so the bag holds the first message on), then the rest of the launch file's
nodes, until the evaluator has written its report and the recorder records every stream of
the graph; then every node is stopped (SIGINT, as Ctrl-C) and the bag is closed. Free of
rclpy: the nodes are processes.
"""

import time
from collections.abc import Callable, Mapping
from pathlib import Path

from piano_graph import launch_file, topics
from piano_graph.processes import LoggedProcess

PERFORMANCE_LAUNCH = ("piano_graph", "performance.launch.yaml")
_RECORDER = ("piano_eval", "record")
RECORDER_TIMEOUT = 60.0  # s for the recorder to find a stream the graph already published


class PerformanceError(RuntimeError):
    """No performance took place: a node is not built, died, or the report never came."""


def wait_for(condition, processes, timeout: float, what: str) -> None:
    """Waits until ``condition()``; fails naming ``what`` if a process dies or time runs out."""
    deadline = time.monotonic() + timeout
    while not condition():
        dead = [p for p in processes if not p.running()]
        if dead:
            raise PerformanceError("; ".join(f"{p.name} exited: {p.last_line()}" for p in dead))
        if time.monotonic() > deadline:
            raise PerformanceError(f"no {what} after {timeout:.0f} s")
        time.sleep(0.1)


def perform(
    arguments: Mapping[str, str],
    out: Path,
    timeout: float,
    announce: Callable[[str], None] = print,
) -> tuple[Path, Path]:
    """Plays one episode with the performance launch file's ``arguments`` (``piece``,
    ``player``, ``seed``...); the bag goes to OUT/bag, the report to OUT/report.json and each
    node's output to OUT/NAME.log. Returns the bag's and the report's paths."""
    bag, report = out / "bag", out / "report.json"
    try:
        nodes = launch_file.load(
            launch_file.find_launch_file(*PERFORMANCE_LAUNCH),
            {**arguments, "bag": str(bag), "report": str(report)},
        )
    except launch_file.LaunchFileError as error:
        raise PerformanceError(str(error)) from None
    missing = [
        f"{node.package} {node.executable}"
        for node in nodes
        if launch_file.executable_path(node.package, node.executable) is None
    ]
    if missing:
        raise PerformanceError(
            f"not built: {', '.join(missing)} (./scripts/setup builds the workspace)"
        )
    launched, recorder = [], None
    try:
        for node in nodes:
            announce(f"{node.label}: ros2 run {node.package} {node.executable}")
            process = LoggedProcess(node.command(), out / f"{node.label}.log", name=node.label)
            launched.append(process)
            if (node.package, node.executable) == _RECORDER:
                recorder = process
                wait_for(
                    lambda: "recording" in process.output or bag.exists(),
                    launched,
                    30,
                    "recorder",
                )
        wait_for(report.exists, launched, timeout, "report from the evaluator")
        if recorder is not None:
            # The recorder subscribes to a topic once discovery shows it, which on a loaded
            # machine can come after a short episode ended; the step streams keep their
            # history for a late listener, which it gets only once the publisher has matched
            # the new subscription, so the graph stays up until a message of each has come.
            streams = graph_topics(arguments.get("namespace", "/"))
            wait_for(
                lambda: all(f"first message on {t}\n" in recorder.output for t in streams),
                launched,
                RECORDER_TIMEOUT,
                f"message recorded on each of {', '.join(streams)}",
            )
    except PerformanceError as error:
        logs = ", ".join(str(p.log_path) for p in launched)
        raise PerformanceError(f"{error} (logs: {logs})") from None
    finally:
        for process in reversed(launched):
            process.stop()
    return bag, report


def graph_topics(namespace: str) -> list[str]:
    """The topics of the performance graph's streams when it runs under ``namespace``."""
    topic_namespace = namespace.rstrip("/") + "/" + topics.NAMESPACE
    return [topics.full_name(stream, topic_namespace) for stream in topics.TYPES]

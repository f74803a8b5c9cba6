"""Fixtures shared by every test of the project: isolated ROS graphs of real processes."""

import itertools
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from piano_graph.processes import LoggedProcess

ROOT = Path(__file__).resolve().parent
_domains = itertools.count()


def _next_domain_id() -> int:
    # 1..100: valid Fast DDS domains on Linux; spread by pid so parallel runs rarely meet.
    return 1 + (os.getpid() * 7 + next(_domains)) % 100


class Graph:
    """Starts processes in one isolated ROS domain and stops them all at teardown."""

    def __init__(self, tmp_path):
        self.domain_id = _next_domain_id()
        self.env = dict(os.environ)
        self.env["ROS_DOMAIN_ID"] = str(self.domain_id)
        self.env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
        self.env["PYTHONUNBUFFERED"] = "1"
        self.tmp_path = tmp_path
        self.processes = []

    def start(self, *cmd) -> LoggedProcess:
        log = self.tmp_path / f"process_{len(self.processes)}.log"
        process = LoggedProcess(cmd, log, env=self.env, cwd=ROOT)
        self.processes.append(process)
        return process

    def ros2(self, *args) -> LoggedProcess:
        return self.start("ros2", *args)

    def run(self, *cmd, timeout=60.0) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(c) for c in cmd],
            env=self.env,
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout,
        )

    def stop_all(self):
        for process in reversed(self.processes):
            process.stop()


@pytest.fixture
def make_graph(tmp_path):
    """A factory of fresh ROS domains; their processes are stopped at teardown."""
    graphs = []

    def make():
        path = tmp_path / f"graph_{len(graphs)}"
        path.mkdir()
        graphs.append(Graph(path))
        return graphs[-1]

    yield make
    for g in graphs:
        g.stop_all()


@pytest.fixture
def graph(make_graph):
    """A fresh ROS domain for the processes this test starts."""
    return make_graph()


@pytest.fixture
def ros_node(graph):
    """An rclpy node in this test's process, in the graph's domain; spin it with `spin_until`."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=graph.domain_id)
    # No parameter services: a recorder asks every node for its parameters, and this node,
    # spun only while a test waits, would answer after the recorder has gone.
    node = rclpy.create_node(
        f"test_{os.getpid()}", context=context, start_parameter_services=False
    )
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin_until(condition, timeout=20.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            executor.spin_once(timeout_sec=0.05)
        return condition()

    node.spin_until = spin_until
    yield node
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


@pytest.fixture
def python():
    """The interpreter running the tests (the project's venv)."""
    return sys.executable


@pytest.fixture
def twinkle_opening(tmp_path):
    """(MIDI path, steps): twinkle's first 1.5 s, exported to a MIDI file of its own."""
    from piano_score.music import export, load_score

    score = load_score("twinkle")
    path = tmp_path / "opening.mid"
    opening = [n for n in score.notes if n.offset <= 1.5]
    export(type(score)(notes=opening, sustain=[], name="opening"), path)
    return path, len(load_score(str(path)).trajectory())

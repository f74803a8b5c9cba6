"""LoggedProcess: a stop leaves no process of it behind."""

import os
import time

from piano_graph.processes import LoggedProcess


def _alive(pid: int) -> bool:
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def _ends_soon(pid: int) -> bool:
    """Whether ``pid`` is gone within a few seconds (a killed orphan is reaped by init)."""
    deadline = time.monotonic() + 5
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not _alive(pid)


def test_stop_ends_what_the_process_left_running(tmp_path):
    pid_file = tmp_path / "child.pid"
    # as a `ros2 run` that ended before it could pass Ctrl-C on to its node
    launcher = f"sleep 300 & echo $! > {pid_file}; exit 0"
    process = LoggedProcess(["bash", "-c", launcher], tmp_path / "log")
    deadline = time.monotonic() + 10
    while not (pid_file.exists() and pid_file.read_text().strip()):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    child = int(pid_file.read_text())
    process.wait()
    assert _alive(child)  # the launcher has gone, its child has not
    assert process.stop(timeout=2) == 0
    assert _ends_soon(child)


def test_stop_of_a_process_that_ignores_ctrl_c_kills_it(tmp_path):
    process = LoggedProcess(["bash", "-c", "trap '' INT; sleep 300"], tmp_path / "log")
    time.sleep(0.3)
    before = time.monotonic()
    assert process.stop(timeout=1) == -9
    assert time.monotonic() - before < 10 and _ends_soon(process.pid)
    assert os.getpgid(os.getpid()) != process.pid  # it ran in a session of its own

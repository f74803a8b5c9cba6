"""A node (or any command) run as a child process with its output in a log file.

Used by ``./scripts/play`` to start the graph, by the graph tests and by the benchmarks, so
that every one of them starts, watches and stops nodes the same way: stopping is SIGINT, as
Ctrl-C (a node then closes its files and DDS releases its shared memory), and SIGKILL only if
that does not end it in time.
"""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

_POLL_S = 0.05


class ProcessOutputTimeout(RuntimeError):
    """The process did not print what was waited for (its output is in the message)."""


class LoggedProcess:
    """A running command whose stdout and stderr go to ``log_path``.

    Args:
        cmd: the command line (items are turned into strings).
        log_path: the log file, created or truncated.
        env: the environment (default: this process's).
        cwd: the working directory (default: this process's).
        name: what messages call it (default: the command).
    """

    def __init__(self, cmd, log_path: Path, env=None, cwd=None, name: str | None = None):
        self.cmd = [str(c) for c in cmd]
        self.name = name or " ".join(self.cmd)
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "w")
        # A session of its own: stopping it reaches whatever it started (the node under a
        # `ros2 run`), even where that outlives it.
        self.popen = subprocess.Popen(
            self.cmd,
            env=env,
            cwd=cwd,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.popen.pid

    def running(self) -> bool:
        return self.popen.poll() is None

    @property
    def output(self) -> str:
        """Everything it printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def last_line(self) -> str:
        """The last line it printed (a node's one-line reason when it fails to start), leaving
        out the ``ros2 run`` stand-in's own lines."""
        lines = [
            line
            for line in self.output.splitlines()
            if line.strip() and not line.startswith("[ros2run]")
        ]
        return lines[-1] if lines else "(no output)"

    def wait_for(self, pattern: str, timeout: float = 20.0) -> re.Match:
        """Waits until the output matches ``pattern`` (a regex).

        Raises:
            ProcessOutputTimeout: if time runs out or the process ends first.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            match = re.search(pattern, self.output)
            if match:
                return match
            if not self.running():
                break
            time.sleep(_POLL_S)
        raise ProcessOutputTimeout(
            f"{self.name}: no output matching {pattern!r} (exit code {self.popen.poll()}); "
            f"output:\n{self.output}"
        )

    def wait(self, timeout: float = 30.0) -> int:
        """Waits for it to end; its exit code."""
        return self.popen.wait(timeout=timeout)

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGKILL if it has not ended after ``timeout`` s; its exit code.

        What it started and left behind (a node whose ``ros2 run`` ended first) gets the same:
        SIGINT, then SIGKILL, so that no process of it outlives the stop.
        """
        if self.running():
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self._signal_group(signal.SIGKILL)
                self.popen.wait()
        if self._signal_group(signal.SIGINT):
            deadline = time.monotonic() + timeout
            while self._signal_group(0) and time.monotonic() < deadline:
                time.sleep(_POLL_S)
            self._signal_group(signal.SIGKILL)
        self._log.close()
        return self.popen.returncode

    def _signal_group(self, signum: int) -> bool:
        """Sends ``signum`` to every process of its session; whether any was left."""
        try:
            os.killpg(self.popen.pid, signum)
        except ProcessLookupError:
            return False
        return True

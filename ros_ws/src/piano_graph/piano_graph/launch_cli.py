"""``launch``: starts the nodes of a YAML launch file, as ``ros2 launch`` does.

    launch PKG FILE.launch.yaml [NAME:=VALUE ...] [--show-args] [--print]
    launch PATH/TO/FILE.launch.yaml [NAME:=VALUE ...]

The ``ros2`` stand-in runs it as ``ros2 launch``. The file is read by
:mod:`piano_graph.launch_file`. Each node's output is printed line by line after its name in
brackets. Ctrl-C or SIGTERM stops every node: SIGINT, then SIGTERM and at last SIGKILL to
those that have not ended after a grace period. Each node that ends is named with its exit
code or signal; the launch ends once all have, with status 1 if any failed.
"""

import argparse
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from piano_graph.launch_file import (
    LaunchFileError,
    declared_arguments,
    executable_path,
    find_launch_file,
    load,
    parse_launch_arguments,
)

# How long each signal of a stop gets before the next, stronger one is sent.
STOP_SEQUENCE = ((signal.SIGINT, 10.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0))
_POLL_S = 0.05
_print_lock = threading.Lock()


def say(line: str) -> None:
    """One line of output, whole even while nodes print."""
    with _print_lock:
        print(line, flush=True)


class NodeRun:
    """A started node: its process and the thread that relays its output."""

    def __init__(self, label: str, command: list[str], env: dict):
        self.label = label
        # Its own process group: a Ctrl-C in the terminal reaches the launch only, which then
        # stops every node once, in order.
        self.popen = subprocess.Popen(
            command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, process_group=0
        )
        self.stopped_by: signal.Signals | None = None
        self.relay = threading.Thread(target=self._relay_output, daemon=True)
        self.relay.start()

    def _relay_output(self) -> None:
        for line in self.popen.stdout:
            say(f"[{self.label}] {line.decode(errors='replace').rstrip()}")

    def signal(self, signum: signal.Signals) -> None:
        if self.popen.poll() is None:
            self.stopped_by = signum
            self.popen.send_signal(signum)

    def outcome(self) -> tuple[str, bool]:
        """How it ended, and whether that is a failure."""
        code = self.popen.returncode
        if code >= 0:
            return f"exited with code {code}", code != 0
        signum = signal.Signals(-code)
        # Ending by the SIGINT or SIGTERM of a stop is ending as asked; SIGKILL is not.
        asked = signum == self.stopped_by and signum != signal.SIGKILL
        return f"killed by {signum.name}", not asked


def resolve_launch_file(first: str, rest: list[str]) -> tuple[Path, list[str]]:
    """(launch file, launch arguments) of `PKG FILE args...` or `PATH args...`."""
    if Path(first).is_file():
        return Path(first), rest
    if not rest:
        raise LaunchFileError(
            f"which launch file of {first}? Give PKG FILE.launch.yaml [NAME:=VALUE ...]"
        )
    return find_launch_file(first, rest[0]), rest[1:]


def describe_arguments(path: Path) -> str:
    """The declared arguments, as ``ros2 launch --show-args`` lists them."""
    arguments = declared_arguments(path)
    if not arguments:
        return "No arguments."
    lines = ["Arguments (pass arguments as '<name>:=<value>'):", ""]
    for argument in arguments:
        lines += [f"    '{argument.name}':", f"        {argument.description}"]
        if argument.default is not None:
            lines.append(f"        (default: '{argument.default}')")
        lines.append("")
    return "\n".join(lines).rstrip()


def run(nodes, executables) -> int:
    """Runs the nodes until all have ended; 1 if any failed."""
    stop_requested = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop_requested.set())
    env = {**os.environ, "PYTHONUNBUFFERED": os.environ.get("PYTHONUNBUFFERED", "1")}
    labels = unique_labels([node.label for node in nodes])
    runs = []
    for node, executable, label in zip(nodes, executables, labels):
        if stop_requested.is_set():
            break
        runs.append(NodeRun(label, [executable, *node.arguments, *node.ros_arguments()], env))
        say(f"[launch] started {label} (pid {runs[-1].popen.pid}): {shlex.join(node.command())}")
    running, failed = list(runs), []
    stop_steps, next_step_at = iter(STOP_SEQUENCE), None
    while running:
        for ended in [r for r in running if r.popen.poll() is not None]:
            running.remove(ended)
            ended.relay.join(timeout=1.0)  # its last lines before the word on its end
            outcome, failure = ended.outcome()
            say(f"[launch] {ended.label} {outcome}")
            if failure:
                failed.append(ended.label)
        if (
            running
            and stop_requested.is_set()
            and (next_step_at is None or time.monotonic() >= next_step_at)
        ):
            signum, grace_s = next(stop_steps, STOP_SEQUENCE[-1])
            names = ", ".join(r.label for r in running)
            say(f"[launch] stopping {names} ({signum.name})")
            for node_run in running:
                node_run.signal(signum)
            next_step_at = time.monotonic() + grace_s
        time.sleep(_POLL_S)
    if failed:
        say(f"[launch] failed: {', '.join(failed)}")
    return 1 if failed else 0


def unique_labels(labels: list[str]) -> list[str]:
    """The labels, a repeated one numbered from its second use on (name-2, name-3...)."""
    seen: dict[str, int] = {}
    unique = []
    for label in labels:
        seen[label] = seen.get(label, 0) + 1
        unique.append(label if seen[label] == 1 else f"{label}-{seen[label]}")
    return unique


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="launch", description=__doc__.splitlines()[0])
    parser.add_argument("package", metavar="PKG|PATH", help="a package, or a launch file's path")
    parser.add_argument(
        "words", nargs="*", metavar="FILE NAME:=VALUE", help="the launch file, its arguments"
    )
    parser.add_argument(
        "-s", "--show-args", "--show-arguments", action="store_true",
        help="list the launch file's arguments and exit",
    )  # fmt: skip
    parser.add_argument(
        "-p", "--print", "--print-description", action="store_true",
        help="print the command line of each node it would start and exit",
    )  # fmt: skip
    args = parser.parse_intermixed_args(argv)
    try:
        path, words = resolve_launch_file(args.package, args.words)
        if args.show_args:
            print(describe_arguments(path))
            return 0
        nodes = load(path, parse_launch_arguments(words))
        if args.print:
            for node in nodes:
                print(shlex.join(node.command()))
            return 0
        executables = [executable_path(node.package, node.executable) for node in nodes]
        missing = [f"{n.package} {n.executable}" for n, e in zip(nodes, executables) if not e]
        if missing:
            raise LaunchFileError(f"not built, so nothing was started: {', '.join(missing)}")
    except LaunchFileError as error:
        print(f"launch: {error}", file=sys.stderr)
        return 1
    return run(nodes, [str(e) for e in executables])


if __name__ == "__main__":
    sys.exit(main())

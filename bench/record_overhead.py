"""Lockstep loop rate of the graph with and without the recorder, and their ratio.

sim_node, score_node and a driver (a child process answering every KeyboardState with a zero
HandCommand) run the piece for a few episodes, once alone and once with ``record`` writing
every /piano topic to a bag. The driver times the sim's KeyboardState stream: an episode's rate
is its steps from state 1 to the last state over the seconds between their arrivals (state 0
waits for the graph to start). Each configuration reports the median over its episodes; the
runs alternate between the two. The CPU seconds each process spent on the run (after its
start-up) come with the figures, and the recorder's CPU time per step.

    python bench/record_overhead.py [--piece P] [--episodes 2] [--rounds 2] [--json OUT]
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from piano_graph.processes import LoggedProcess

NUM_ACTUATORS = 45
END_EVENT = 1
TIMEOUT_S = 120
STARTUP_S = 4.0


def run_driver(episodes: int, out_path: str) -> None:
    """Answers every state with zeros; writes each episode's (steps, rate) when all are done."""
    import rclpy

    from piano_graph import ros_graph
    from piano_interfaces.msg import EpisodeEvent, HandCommand, KeyboardState

    rclpy.init()
    node = rclpy.create_node("bench_driver")
    publisher = node.create_publisher(
        HandCommand, ros_graph.TOPIC_COMMAND, ros_graph.STEP_HISTORY_QOS
    )
    arrivals: dict[tuple[int, int], float] = {}
    ends: dict[int, int] = {}

    def on_keyboard(msg):
        if (msg.episode, msg.step) not in arrivals:
            arrivals[msg.episode, msg.step] = time.monotonic()
            command = HandCommand(episode=msg.episode, step=msg.step)
            command.position = [0.0] * NUM_ACTUATORS
            publisher.publish(command)

    def on_episode(msg):
        if msg.event == END_EVENT:
            ends[msg.episode] = msg.step

    node.create_subscription(
        KeyboardState, ros_graph.TOPIC_KEYBOARD, on_keyboard, ros_graph.STEP_QOS
    )
    node.create_subscription(
        EpisodeEvent, ros_graph.TOPIC_EPISODE, on_episode, ros_graph.EPISODE_QOS
    )

    def finished():
        return len(ends) >= episodes and all((e, t) in arrivals for e, t in ends.items())

    deadline = time.monotonic() + TIMEOUT_S
    while not finished() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    results = [
        {"steps": t, "steps_per_s": (t - 1) / (arrivals[e, t] - arrivals[e, 1])}
        for e, t in sorted(ends.items())
        if (e, t) in arrivals and (e, 1) in arrivals
    ]
    Path(out_path).write_text(json.dumps(results))
    node.destroy_node()
    rclpy.try_shutdown()


def measure(piece: str, episodes: int, recording: bool, domain_id: int, tmp: Path) -> dict:
    """Per-episode loop rates of one configuration, and the CPU seconds of each process."""
    name = "recording" if recording else "plain"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_LOG_DIR=str(tmp / "ros_log"))
    out = tmp / f"{name}.json"
    python = [sys.executable, "-m"]
    commands = {
        "score_node": [*python, "piano_score.score_node", "--ros-args", "-p", f"piece:={piece}"],
        "driver": [
            sys.executable,
            __file__,
            "--role",
            "driver",
            "--episodes",
            episodes,
            "--out",
            out,
        ],
    }
    if recording:
        commands["record"] = [*python, "piano_eval.record", "-o", tmp / "bag"]
    sim = [*python, "piano_sim.sim_node", "--ros-args", "-p", f"max_episodes:={episodes}"]
    processes = {}
    try:
        for process_name, command in commands.items():
            processes[process_name] = LoggedProcess(
                command, tmp / f"{name}_{process_name}.log", env=env
            )
        time.sleep(STARTUP_S)  # imports done: what follows is the run's own work
        before = {n: _cpu_seconds(p.pid) for n, p in processes.items()}
        processes["sim_node"] = LoggedProcess(sim, tmp / f"{name}_sim_node.log", env=env)
        before["sim_node"] = 0.0
        processes["driver"].wait(timeout=TIMEOUT_S + 30)
        cpu = {n: _cpu_seconds(p.pid) - before[n] for n, p in processes.items() if n != "driver"}
    finally:
        for process in reversed(processes.values()):
            process.stop(timeout=15)
    results = json.loads(out.read_text()) if out.is_file() else []
    if len(results) < episodes:
        raise SystemExit(
            f"record_overhead: the {name} run timed {len(results)}/{episodes} episodes"
        )
    return {"episodes": results, "cpu_s": cpu}


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a running process (Linux /proc); NaN where unavailable."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--piece", default="c_major_scale_one_hand")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per run")
    parser.add_argument("--rounds", type=int, default=2, help="runs of each configuration")
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument(
        "--role", choices=["bench", "driver"], default="bench", help=argparse.SUPPRESS
    )
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "driver":
        run_driver(args.episodes, args.out)
        return
    base_domain = 1 + os.getpid() % 90
    runs = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        # Alternating the configurations spreads the load of whatever else runs on the host.
        for round_index in range(args.rounds):
            for recording in (False, True):
                directory = Path(tmp) / f"round_{round_index}_{int(recording)}"
                directory.mkdir()
                domain_id = base_domain + 2 * round_index + recording
                runs[recording].append(
                    measure(args.piece, args.episodes, recording, domain_id, directory)
                )
    plain, recorded = (
        float(np.median([e["steps_per_s"] for run in runs[r] for e in run["episodes"]]))
        for r in (False, True)
    )
    recorded_steps = sum(e["steps"] for run in runs[True] for e in run["episodes"])
    recorder_ms = 1000 * sum(run["cpu_s"]["record"] for run in runs[True]) / recorded_steps
    result = {
        "loop_steps_per_s": plain,
        "loop_steps_per_s_recording": recorded,
        "ratio": recorded / plain,
        "piece": args.piece,
        "recorder_cpu_ms_per_step": recorder_ms,
        "cpu_count": os.cpu_count(),
        "runs": {"plain": runs[False], "recording": runs[True]},
    }
    print(
        f"{args.piece}, {args.rounds} x {args.episodes} episodes each: {plain:.1f} steps/s "
        f"alone, {recorded:.1f} steps/s recording, ratio {recorded / plain:.3f}; the recorder "
        f"uses {recorder_ms:.2f} ms CPU per step"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()

"""Faults a new user meets in the first hour, each checked through real processes of the graph."""

import time

import pytest

from piano_graph.processes import LoggedProcess

PIECE = "twinkle"  # 161 steps
PLAYERS = {
    "expert": ("piano_expert", "expert_node", f"piece:={PIECE}"),
    "policy": ("piano_policy", "policy_node", "seed:=3"),
}


def start_in(graph, directory, *cmd) -> LoggedProcess:
    """A process of `graph` run in `directory` (the graph's own run in the repository root)."""
    directory.mkdir(exist_ok=True)
    log = graph.tmp_path / f"process_{len(graph.processes)}.log"
    process = LoggedProcess(cmd, log, env=graph.env, cwd=directory)
    graph.processes.append(process)
    return process


def node_lines(process) -> list[str]:
    """What a node printed, without the ``ros2 run`` stand-in's lines."""
    return [line for line in process.output.splitlines() if not line.startswith("[ros2run]")]


def ros_args(*parameters) -> list[str]:
    return ["--ros-args"] + [word for p in parameters for word in ("-p", p)]


@pytest.mark.parametrize(
    "parameter, problem",
    [
        ("republish_period:=0.0", "republish_period must be > 0 s, got 0.0"),
        ("republish_period:=-1.5", "republish_period must be > 0 s, got -1.5"),
        ("republish_period:=0", "parameter 'republish_period' to '0' of type 'INTEGER'"),
        ("max_episodes:=-1", "max_episodes must be >= 0 (0: run forever), got -1"),
    ],
)
def test_sim_node_refuses_a_bad_parameter_in_one_line(graph, parameter, problem):
    sim = graph.ros2("run", "piano_sim", "sim_node", *ros_args(parameter))
    assert sim.wait(timeout=60) == 2, sim.output
    (line,) = node_lines(sim)
    assert line.startswith("sim_node: ") and problem in line, line


@pytest.mark.parametrize(
    "parameter, problem",
    [("lookahead:=-1", "lookahead must be >= 0, got -1"),
     ("encoder:=transformer", "unknown encoder 'transformer'")],
)  # fmt: skip
def test_policy_node_refuses_a_bad_parameter_in_one_line(graph, parameter, problem):
    policy = graph.ros2("run", "piano_policy", "policy_node", *ros_args(parameter))
    assert policy.wait(timeout=60) == 2, policy.output
    (line,) = node_lines(policy)
    assert line.startswith("policy_node: ") and problem in line, line


def test_the_sims_start_says_what_it_waits_for_and_refuses_a_bad_period(graph):
    sim = graph.ros2("run", "piano_sim", "sim_node", *ros_args("wait_for_subscribers:=2"))
    sim.wait_for(
        "waiting for 2 subscribers of /piano/keyboard before the first episode: 0 so far; no "
        "subscriber yet on /piano/joint_states, /piano/keyboard; no publisher yet on "
        "/piano/goal, /piano/command",
        timeout=60,
    )
    refused = graph.run("ros2", "param", "set", "/sim_node", "republish_period", "0.0")
    assert refused.returncode == 1, refused
    assert refused.stdout.strip() == (
        "Setting parameter failed: republish_period must be > 0 s, got 0.0"
    )
    graph.ros2("run", "piano_score", "score_node", *ros_args(f"piece:={PIECE}"))
    # a few seconds later: the score listens to the keyboard and publishes goals
    sim.wait_for(
        "before the first episode: 1 so far; no subscriber yet on /piano/joint_states; no "
        "publisher yet on /piano/command\n",
        timeout=30,
    )
    assert "episode 0" not in sim.output


@pytest.mark.parametrize("player", PLAYERS)
def test_a_restarted_sim_plays_at_the_pace_of_the_first_and_the_evaluator_reports_it(
    graph, ros_node, tmp_path, python, player
):
    """The sim killed mid-piece and started again, under the same score, player and evaluator.

    The expert used to drop the new sim's first joint states (it kept the states of the highest
    stamps, the old sim's), so that every step waited for the state to be published again.
    """
    from piano_graph.ros_graph import EPISODE_QOS, STEP_QOS
    from piano_interfaces.msg import EpisodeEvent, HandCommand, KeyboardState

    states, commands, events = [], [], []
    ros_node.create_subscription(
        KeyboardState, "/piano/keyboard", lambda m: states.append((time.monotonic(), m)), STEP_QOS
    )
    ros_node.create_subscription(HandCommand, "/piano/command", commands.append, STEP_QOS)
    ros_node.create_subscription(EpisodeEvent, "/piano/episode", events.append, EPISODE_QOS)
    package, executable, parameter = PLAYERS[player]
    playing = graph.ros2("run", package, executable, *ros_args(parameter))
    playing.wait_for("expert planned|no checkpoint", timeout=60)
    graph.ros2("run", "piano_score", "score_node", *ros_args(f"piece:={PIECE}"))
    # no report_path: it writes no file where it runs
    evaluator = start_in(graph, tmp_path / "cwd", "ros2", "run", "piano_eval", "evaluator_node")
    evaluator.wait_for("no report file", timeout=60)
    sim_args = ["-m", "piano_sim.sim_node", *ros_args("wait_for_subscribers:=4")]
    first = graph.start(python, *sim_args)  # no ros2 stand-in: SIGKILL ends the node itself
    assert ros_node.spin_until(lambda: states and states[-1][1].step >= 40, 60), first.output
    first.popen.kill()
    first.wait()
    old = list(states)
    second = graph.start(python, *sim_args, "-p", "max_episodes:=1")
    ended = lambda: any(e.event == EpisodeEvent.END for e in events)  # noqa: E731
    assert ros_node.spin_until(ended, 60), second.output + playing.output
    ros_node.spin_until(lambda: False, 0.5)  # the last states and commands
    new = states[len(old) :]
    while new and new[0][1].step > 0:  # the killed sim's last states, still in flight
        new.pop(0)
    steps = [m.step for _, m in new]
    # every state published once (step 0 may wait for the last subscriptions): none waited
    # for the republish period
    assert steps[steps.count(0) :] == list(range(1, 162)), steps
    answered = [c.step for c in commands if c.step > 0]
    assert answered[-160:] == list(range(1, 161))

    def steps_per_second(timed):
        (t0, m0), (t1, m1) = timed[0], timed[-1]
        return (m1.step - m0.step) / (t1 - t0)

    old_rate = steps_per_second([s for s in old if s[1].step >= 5])
    new_rate = steps_per_second([s for s in new if s[1].step >= 5])
    assert new_rate > old_rate / 3, (old_rate, new_rate)
    print(f"steps/s: first sim {old_rate:.1f}, second sim {new_rate:.1f}")

    (end,) = [e for e in events if e.event == EpisodeEvent.END]
    assert (end.episode, end.step, end.num_steps, end.piece) == (0, 161, 161, PIECE)
    evaluator.wait_for(f"episode 0 '{PIECE}': 161 steps", timeout=10)
    assert (
        "episode 0 not scored: unfinished when a new sim started (episode 0 came again)"
        in evaluator.output
    )
    assert list((tmp_path / "cwd").iterdir()) == []


def test_the_evaluator_names_an_episode_whose_start_it_missed_and_scores_the_next(graph, ros_node):
    from piano_graph.ros_graph import STEP_QOS
    from piano_interfaces.msg import HandCommand

    commands = []
    ros_node.create_subscription(HandCommand, "/piano/command", commands.append, STEP_QOS)
    expert = graph.ros2("run", *PLAYERS["expert"][:2], *ros_args(PLAYERS["expert"][2]))
    expert.wait_for("expert planned", timeout=60)
    graph.ros2("run", "piano_score", "score_node", *ros_args(f"piece:={PIECE}"))
    sim = graph.ros2("run", "piano_sim", "sim_node", *ros_args("max_episodes:=2"))
    assert ros_node.spin_until(lambda: commands and commands[-1].step >= 10, 60), sim.output
    expert.stop()  # the graph waits at a step of episode 0 while the evaluator comes
    evaluator = graph.ros2("run", "piano_eval", "evaluator_node")
    evaluator.wait_for("evaluating every episode", timeout=60)
    ros_node.spin_until(lambda: False, 2.0)  # its subscriptions matched
    graph.ros2("run", *PLAYERS["expert"][:2], *ros_args(PLAYERS["expert"][2]))
    match = evaluator.wait_for(
        r"episode 0 not scored: its start was missed: its first (goal|state) came at step (\d+)",
        timeout=60,
    )
    assert int(match.group(2)) > 10
    evaluator.wait_for(f"episode 1 '{PIECE}': 161 steps, key P/R/F1", timeout=60)
    assert "sustain F1 n/a" in evaluator.output  # twinkle has no pedal


def test_a_file_that_is_not_a_checkpoint_is_refused_in_one_line_and_the_node_serves(
    graph, tmp_path
):
    notes = tmp_path / "notes.txt"
    notes.write_text("the weights are on the other laptop\n")
    reason = f"checkpoint {notes} is not a torch checkpoint file"
    playing = graph.ros2("run", "piano_policy", "policy_node", *ros_args(f"checkpoint:={notes}"))
    playing.wait_for("instead: playing a freshly initialised", timeout=60)
    assert f"checkpoint refused: {reason}\n" in playing.output
    answer = graph.run("ros2", "param", "set", "/policy_node", "checkpoint", str(notes))
    assert answer.returncode == 1
    assert answer.stdout.strip() == f"Setting parameter failed: {reason}"
    playing.wait_for(f"refused, the current network keeps playing: {reason}", timeout=10)
    assert playing.popen.poll() is None and "Traceback" not in playing.output


def test_playing_a_damaged_bag_exits_with_2_as_info_does(graph, ros_node, tmp_path):
    import struct

    from mcap.reader import make_reader
    from std_msgs.msg import Int32

    from piano_eval.bag import BagWriter

    bag = tmp_path / "counts"
    with BagWriter(bag, compression="none", flush_interval=0.0) as writer:
        writer.add_topic("/piano/count", "std_msgs/msg/Int32")
        for i in range(20):
            data = b"\x00\x01\x00\x00" + struct.pack("<i", i)
            writer.write("/piano/count", data, 1_800_000_000_000_000_000 + i * 1_000_000)
    with open(bag / "counts_0.mcap", "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    tenth = sorted(c.chunk_start_offset + c.chunk_length for c in chunks)[9]
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut_0.mcap").write_bytes((bag / "counts_0.mcap").read_bytes()[: tenth + 5])
    counts = []
    ros_node.create_subscription(Int32, "/piano/count", lambda m: counts.append(m.data), 100)
    assert graph.run("ros2", "bag", "info", cut).returncode == 2
    player = graph.ros2("bag", "play", cut, "--wait-for-subscribers", "10")
    ros_node.spin_until(lambda: player.popen.poll() is not None, 30)
    assert player.wait(timeout=10) == 2, player.output
    ros_node.spin_until(lambda: False, 0.5)
    assert counts == list(range(10))  # the messages of the complete chunks
    assert "play: the bag is damaged, only its readable part was played: " in player.output

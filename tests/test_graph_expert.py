"""expert_node in the graph plays exactly what the in-process expert plays."""

import numpy as np
import pytest

from piano_score.config import ScoreConfig, load_trajectory
from piano_score.music import export, load_score

# a small search: windows of 5 steps, four candidates in one round (two windows gain)
SEARCH = {"window": 5, "extra": 1, "samples": 4, "iterations": 1}


@pytest.mark.parametrize("search", [False, True], ids=["plan", "forearm search"])
def test_expert_node_gives_the_in_process_experts_commands(graph, ros_node, tmp_path, search):
    from piano_interfaces.msg import EpisodeEvent, HandCommand
    from piano_policy.expert import Expert
    from piano_policy.forearm_search import ForearmSearch, SearchConfig
    from piano_score.ros_graph import EPISODE_QOS, STEP_HISTORY_QOS
    from piano_sim.env import make_env

    score = load_score("twinkle")
    piece = tmp_path / "opening.mid"
    export(type(score)(notes=[n for n in score.notes if n.offset <= 2.0], sustain=[],
                       name="opening"), piece)  # fmt: skip
    commands, events = [], []
    # with the publisher's history: the graph may play its first steps before this matches
    ros_node.create_subscription(HandCommand, "/piano/command", commands.append, STEP_HISTORY_QOS)
    ros_node.create_subscription(EpisodeEvent, "/piano/episode", events.append, EPISODE_QOS)
    parameters = [f"piece:={piece}"]
    if search:
        parameters += ["forearm_search:=true"] + [f"search.{k}:={v}" for k, v in SEARCH.items()]
    arguments = [word for parameter in parameters for word in ("-p", parameter)]
    expert_node = graph.ros2("run", "piano_policy", "expert_node", "--ros-args", *arguments)
    expert_node.wait_for("expert planned 'opening'", timeout=60)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={piece}")
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")
    ended = ros_node.spin_until(lambda: any(e.event == EpisodeEvent.END for e in events), 120)
    assert ended, sim.output + expert_node.output
    trajectory = load_trajectory(ScoreConfig(piece=str(piece)))
    last = len(trajectory) - 1
    assert ros_node.spin_until(lambda: any(c.step == last for c in commands), timeout=30)
    # an answer is sent again, the same, when the sim publishes a state again (before all
    # nodes were up, or while a search took longer than the sim's republish period)
    answers = {}
    for msg in commands:
        assert list(answers.setdefault(msg.step, msg).position) == list(msg.position), msg.step
    assert [c.step for c in commands] == sorted(c.step for c in commands)
    assert sorted(answers) == list(range(len(trajectory)))
    commands = [answers[step] for step in sorted(answers)]
    assert "is not the expert's piece" not in expert_node.output
    assert "not the expert's copy" not in expert_node.output

    env = make_env(trajectory, seed=0)
    expert = Expert(trajectory, env.physics)
    player = ForearmSearch(expert, env.physics, SearchConfig(**SEARCH)) if search else expert
    env.reset(seed=0)
    for msg in commands:
        expected = player.act(msg.step, env.physics.joint_positions)
        assert np.array_equal(msg.position, expected), msg.step
        env.step_command(np.asarray(msg.position))  # as the sim node applies it
    if search:
        assert any(chosen > planned for _, planned, chosen in player.scores)


def test_expert_node_reports_a_score_of_another_piece(graph, ros_node):
    expert_node = graph.ros2("run", "piano_policy", "expert_node", "--ros-args", "-p",
                             "piece:=twinkle")  # fmt: skip
    expert_node.wait_for("expert planned 'twinkle'", timeout=60)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p",
               "piece:=c_major_scale_one_hand")  # fmt: skip
    graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")
    expert_node.wait_for("is not the expert's piece 'twinkle'", timeout=60)

"""expert_node in the graph plays exactly what the in-process expert plays."""

import numpy as np
import pytest

from piano_score.config import ScoreConfig, load_trajectory
from piano_score.music import export, load_score

# a small search: windows of 5 steps, four candidates in one round (two windows gain)
SEARCH = {"window": 5, "extra": 1, "samples": 4, "iterations": 1}
SEARCH_PARAMETERS = ["forearm_search:=true"] + [f"search.{k}:={v}" for k, v in SEARCH.items()]


def play_the_opening(graph, ros_node, tmp_path, expert_parameters=(), sim_parameters=()):
    """Twinkle's first two seconds through expert_node, score_node and sim_node.

    Returns the trajectory, the command of each step, and the expert node.
    """
    from piano_graph.ros_graph import EPISODE_QOS, STEP_HISTORY_QOS
    from piano_interfaces.msg import EpisodeEvent, HandCommand

    score = load_score("twinkle")
    piece = tmp_path / "opening.mid"
    export(type(score)(notes=[n for n in score.notes if n.offset <= 2.0], sustain=[],
                       name="opening"), piece)  # fmt: skip
    commands, events = [], []
    # with the publisher's history: the graph may play its first steps before this matches
    ros_node.create_subscription(HandCommand, "/piano/command", commands.append, STEP_HISTORY_QOS)
    ros_node.create_subscription(EpisodeEvent, "/piano/episode", events.append, EPISODE_QOS)

    def arguments(parameters):
        return ["--ros-args"] + [word for p in parameters for word in ("-p", p)]

    expert_node = graph.ros2("run", "piano_expert", "expert_node",
                             *arguments([f"piece:={piece}", *expert_parameters]))  # fmt: skip
    expert_node.wait_for("expert planned 'opening'", timeout=60)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={piece}")
    sim = graph.ros2("run", "piano_sim", "sim_node",
                     *arguments(["max_episodes:=1", *sim_parameters]))  # fmt: skip
    ended = ros_node.spin_until(lambda: any(e.event == EpisodeEvent.END for e in events), 120)
    assert ended, sim.output + expert_node.output
    trajectory = load_trajectory(ScoreConfig(piece=str(piece)))
    last = len(trajectory) - 1
    assert ros_node.spin_until(lambda: any(c.step == last for c in commands), timeout=30)
    assert "is not the expert's piece" not in expert_node.output
    # an answer is sent again, the same, when the sim publishes a state again (before all
    # nodes were up, or while a search took longer than the sim's republish period)
    answers = {}
    for msg in commands:
        assert list(answers.setdefault(msg.step, msg).position) == list(msg.position), msg.step
    assert [c.step for c in commands] == sorted(c.step for c in commands)
    assert sorted(answers) == list(range(len(trajectory)))
    return trajectory, [answers[step] for step in sorted(answers)], expert_node


@pytest.mark.parametrize("search", [False, True], ids=["plan", "forearm search"])
def test_expert_node_gives_the_in_process_experts_commands(graph, ros_node, tmp_path, search):
    from piano_expert.expert import Expert
    from piano_expert.forearm_search import ForearmSearch, SearchConfig
    from piano_sim.env import make_env

    trajectory, commands, expert_node = play_the_opening(
        graph, ros_node, tmp_path, SEARCH_PARAMETERS if search else ()
    )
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


def test_the_search_gives_way_to_the_plan_where_the_sim_is_not_the_nodes_copy(
    graph, ros_node, tmp_path
):
    from piano_expert.expert import Expert
    from piano_sim.env import make_env

    # the sim's hands are not gravity-compensated; the expert node's copy's are
    trajectory, commands, expert_node = play_the_opening(
        graph, ros_node, tmp_path, SEARCH_PARAMETERS, ["gravity_compensation:=false"]
    )
    assert "episode 0: at step 1 the sim's joints are not the expert's copy" in expert_node.output
    env = make_env(trajectory, seed=0, gravity_compensation=False)
    expert = Expert(trajectory, make_env(trajectory, seed=0).physics)
    env.reset(seed=0)
    for msg in commands:
        if msg.step >= 1:  # the plan from the step the joints differed
            assert np.array_equal(msg.position, expert.act(msg.step, env.physics.joint_positions))
        env.step_command(np.asarray(msg.position))


def test_expert_node_reports_a_score_of_another_piece(graph, ros_node):
    expert_node = graph.ros2("run", "piano_expert", "expert_node", "--ros-args", "-p",
                             "piece:=twinkle")  # fmt: skip
    expert_node.wait_for("expert planned 'twinkle'", timeout=60)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p",
               "piece:=c_major_scale_one_hand")  # fmt: skip
    graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")
    expert_node.wait_for("is not the expert's piece 'twinkle'", timeout=60)


def test_expert_node_logs_the_notes_it_skips_and_plans_the_rest(graph, tmp_path):
    import re

    from piano_score.notes import Note

    # C4 D4 E4, then C4 with F5: wider than the right hand's span, its C4 gets no finger
    beats = [[60], [62], [64], [60, 77]]
    notes = [
        Note(p, 0.5 * (1 + b), 0.5 * (2 + b), 70) for b, chord in enumerate(beats) for p in chord
    ]
    piece = tmp_path / "wide.mid"
    export(type(load_score("twinkle"))(notes=notes, sustain=[], name="wide"), piece)
    expert_node = graph.ros2("run", "piano_expert", "expert_node", "--ros-args", "-p",
                             f"piece:={piece}")  # fmt: skip
    line = expert_node.wait_for(r"expert planned 'wide' \(\d+ steps\): .*", timeout=60).group()
    assert re.fullmatch(
        r"expert planned 'wide' \(\d+ steps\): 1 note skipped \(no finger\): key 39 \(C4\) "
        r"frames \d+-\d+",
        line,
    ), line

"""expert_node in the graph plays exactly what the in-process expert plays."""

import numpy as np

from piano_score.config import ScoreConfig, load_trajectory
from piano_score.music import export, load_score


def test_expert_node_gives_the_in_process_experts_commands(graph, ros_node, tmp_path):
    from piano_interfaces.msg import EpisodeEvent, HandCommand
    from piano_policy.expert import Expert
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
    expert_node = graph.ros2("run", "piano_policy", "expert_node", "--ros-args", "-p",
                             f"piece:={piece}")  # fmt: skip
    expert_node.wait_for("expert planned 'opening'", timeout=60)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p", f"piece:={piece}")
    sim = graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")
    ended = ros_node.spin_until(lambda: any(e.event == EpisodeEvent.END for e in events), 120)
    assert ended, sim.output + expert_node.output
    trajectory = load_trajectory(ScoreConfig(piece=str(piece)))
    last = len(trajectory) - 1
    assert ros_node.spin_until(lambda: any(c.step == last for c in commands), timeout=30)
    # an answer is sent again when the sim publishes a state again (before all nodes were up)
    steps = [c.step for c in commands]
    assert steps == [0] * steps.count(0) + list(range(1, len(trajectory)))
    assert all(list(c.position) == list(commands[0].position) for c in commands if c.step == 0)
    commands = commands[steps.count(0) - 1 :]
    assert "is not the expert's piece" not in expert_node.output

    env = make_env(trajectory, seed=0)
    expert = Expert(trajectory, env.physics)
    env.reset(seed=0)
    for msg in commands:
        expected = expert.act(msg.step, env.physics.joint_positions)
        assert np.allclose(msg.position, expected, atol=1e-9), msg.step
        # actuator units straight to the task, as the sim node steps it
        env.task.step(np.asarray(msg.position), env.task.goal())


def test_expert_node_reports_a_score_of_another_piece(graph, ros_node):
    expert_node = graph.ros2("run", "piano_policy", "expert_node", "--ros-args", "-p",
                             "piece:=twinkle")  # fmt: skip
    expert_node.wait_for("expert planned 'twinkle'", timeout=60)
    graph.ros2("run", "piano_score", "score_node", "--ros-args", "-p",
               "piece:=c_major_scale_one_hand")  # fmt: skip
    graph.ros2("run", "piano_sim", "sim_node", "--ros-args", "-p", "max_episodes:=1")
    expert_node.wait_for("is not the expert's piece 'twinkle'", timeout=60)

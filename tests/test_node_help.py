"""Every node answers --help with its parameters and exits; the list is what it declares."""

import time

import pytest

NODES = [
    ("piano_sim", "sim_node"),
    ("piano_score", "score_node"),
    ("piano_expert", "expert_node"),
    ("piano_policy", "policy_node"),
    ("piano_policy", "learner_node"),
    ("piano_eval", "evaluator_node"),
]


def help_parameters(graph, package, executable) -> dict[str, str]:
    """The parameters `--help` lists: name -> the rest of its line."""
    result = graph.run("ros2", "run", package, executable, "--help", timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].startswith(f"usage: ros2 run PKG {executable}"), lines[0]
    start = next(i for i, line in enumerate(lines) if line.startswith("parameters ("))
    return dict(line.strip().split(maxsplit=1) for line in lines[start + 1 :])


@pytest.mark.parametrize("package, executable", NODES)
def test_help_lists_each_parameter_with_a_default_and_starts_no_node(graph, package, executable):
    before = time.monotonic()
    parameters = help_parameters(graph, package, executable)
    assert parameters and all("[default: " in text for text in parameters.values())
    assert time.monotonic() - before < 120
    listed = graph.run("ros2", "node", "list", "--spin-time", "2", timeout=60)
    assert executable not in listed.stdout  # it exited; it never joined a graph


def test_help_lists_exactly_the_parameters_a_running_node_declares(graph):
    nodes = [("piano_sim", "sim_node"), ("piano_score", "score_node"),
             ("piano_eval", "evaluator_node"), ("piano_policy", "policy_node")]  # fmt: skip
    started = [graph.ros2("run", package, executable) for package, executable in nodes]
    for (package, executable), process in zip(nodes, started):
        documented = set(help_parameters(graph, package, executable))
        deadline = time.monotonic() + 90
        while True:
            listed = graph.run("ros2", "param", "list", f"/{executable}", timeout=60)
            if listed.returncode == 0 or time.monotonic() > deadline:
                break
            assert process.running(), process.output
        assert listed.returncode == 0, listed.stdout + listed.stderr + process.output
        declared = {line.strip() for line in listed.stdout.splitlines()[1:]}
        assert declared - {"use_sim_time", "start_type_description_service"} == documented


def test_node_help_needs_no_ros_graph():
    # straight from the entry point: rclpy is never initialised
    from piano_score import score_node

    with pytest.raises(SystemExit) as exit_info:
        score_node.main(["score_node", "--help"])
    assert exit_info.value.code == 0

"""Every core module of every package imports without rclpy, quietly, in a fresh interpreter.

Core is the default: a module is ROS-facing only if it is listed here, so a new module that
pulls in rclpy fails this test until it is deliberately made a node module.
"""

import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "ros_ws" / "src"
PACKAGES = [
    "piano_graph",
    "piano_sim",
    "piano_score",
    "piano_expert",
    "piano_policy",
    "piano_eval",
]
# The thin adapters to topics and parameters, which import rclpy by design.
ROS_FACING = {
    "piano_graph.player_topics",
    "piano_graph.ros_graph",
    "piano_eval.bag_ros",
    "piano_eval.evaluator_node",
    "piano_eval.parameters_ros",
    "piano_eval.play",
    "piano_eval.record",
    "piano_expert.expert_node",
    "piano_policy.learner_node",
    "piano_policy.policy_node",
    "piano_score.score_node",
    "piano_sim.sim_node",
}


def core_modules():
    modules = []
    for package in PACKAGES:
        root = SRC / package
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            if name not in ROS_FACING:
                modules.append(name)
    return modules


def test_core_modules_import_without_rclpy_or_test_only_packages():
    modules = core_modules()
    assert {"piano_policy.graph_state", "piano_policy.transitions", "piano_graph.goal_message",
            "piano_eval.evaluation", "piano_sim.env"} <= set(modules)  # fmt: skip
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'rclpy', 'rosbags', 'pytest'}))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "[]\n" and result.stderr == "", result.stdout + result.stderr


def test_every_ros_facing_module_exists():
    for name in ROS_FACING:
        package, module = name.split(".")
        assert (SRC / package / package / f"{module}.py").is_file(), name

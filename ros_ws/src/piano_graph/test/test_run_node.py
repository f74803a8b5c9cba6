"""run_node: a node's main, in a process of its own as `ros2 run` starts it."""

import subprocess
import sys

# The node is built, then the context is shut down before spinning begins, as rclpy's SIGINT
# handler does when Ctrl-C comes right after a node has started.
SHUT_DOWN_BEFORE_SPINNING = """
import rclpy
from piano_graph import ros_graph

def make_node():
    node = rclpy.create_node("early_ctrl_c", start_parameter_services=False)
    rclpy.shutdown()
    return node

ros_graph.run_node("early_ctrl_c", make_node, args=["early_ctrl_c"])
print("ended cleanly")
"""


def test_ctrl_c_before_spinning_is_a_clean_end_not_a_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", SHUT_DOWN_BEFORE_SPINNING],
        capture_output=True,
        text=True,
        timeout=60,
        env={"ROS_LOG_DIR": str(tmp_path), "PATH": "/usr/bin:/bin", **_ros_environment()},
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ended cleanly" and "Traceback" not in result.stderr


def _ros_environment() -> dict:
    import os

    keep = ("PYTHONPATH", "AMENT_PREFIX_PATH", "LD_LIBRARY_PATH", "ROS_DISTRO", "VIRTUAL_ENV")
    return {k: os.environ[k] for k in keep if k in os.environ} | {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": "77",
    }

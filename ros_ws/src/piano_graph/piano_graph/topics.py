"""The graph's streams: their names under the graph's namespace and their message types.

Free of rclpy, so that the tools that read bags (offline evaluation, the learner's bag loader,
films) name the topics exactly as the nodes do (``piano_graph.ros_graph``).
"""

NAMESPACE = "piano"
DEFAULT_NAMESPACE = "/" + NAMESPACE
CLOCK = "/clock"

JOINT_STATES = "joint_states"
KEYBOARD = "keyboard"
GOAL = "goal"
COMMAND = "command"
REWARD = "reward"
EPISODE = "episode"
METRICS = "metrics"

TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    KEYBOARD: "piano_interfaces/msg/KeyboardState",
    GOAL: "piano_interfaces/msg/GoalWindow",
    COMMAND: "piano_interfaces/msg/HandCommand",
    REWARD: "piano_interfaces/msg/RewardTerms",
    EPISODE: "piano_interfaces/msg/EpisodeEvent",
    METRICS: "piano_interfaces/msg/Metrics",
}
END_EVENT = 1  # EpisodeEvent.END: message constants are not part of decoded bag data


def full_name(stream: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """The absolute topic of ``stream`` in the graph under ``namespace``."""
    prefix = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{prefix}/{stream}"

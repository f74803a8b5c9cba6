"""The topics of a player of the graph, shared by policy_node and expert_node so that either
can stand in for the other."""

from sensor_msgs.msg import JointState

from piano_graph import ros_graph
from piano_interfaces.msg import GoalWindow, HandCommand, KeyboardState


def create_player_endpoints(node, on_joints, on_keyboard, on_goal):
    """Subscribes ``node`` to the joint state, keyboard and goal streams; returns its command
    publisher."""
    qos = ros_graph.STEP_QOS
    node.create_subscription(JointState, ros_graph.TOPIC_JOINT_STATES, on_joints, qos)
    node.create_subscription(KeyboardState, ros_graph.TOPIC_KEYBOARD, on_keyboard, qos)
    node.create_subscription(GoalWindow, ros_graph.TOPIC_GOAL, on_goal, qos)
    return node.create_publisher(HandCommand, ros_graph.TOPIC_COMMAND, ros_graph.STEP_HISTORY_QOS)

"""Names, QoS and parameter handling shared by every node of the piano graph.

Topics are relative to the node's namespace under `piano/`, so the default graph lives under
/piano and `-r __ns:=/other` moves a whole graph. Every stream carries (episode, step) and is
joined on it, never on arrival time.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from piano_graph import topics
from piano_graph.parameters import help_text, wants_help

NAMESPACE = topics.NAMESPACE
TOPIC_JOINT_STATES = f"{NAMESPACE}/{topics.JOINT_STATES}"
TOPIC_KEYBOARD = f"{NAMESPACE}/{topics.KEYBOARD}"
TOPIC_GOAL = f"{NAMESPACE}/{topics.GOAL}"
TOPIC_COMMAND = f"{NAMESPACE}/{topics.COMMAND}"
TOPIC_REWARD = f"{NAMESPACE}/{topics.REWARD}"
TOPIC_EPISODE = f"{NAMESPACE}/{topics.EPISODE}"
TOPIC_METRICS = f"{NAMESPACE}/{topics.METRICS}"
TOPIC_CLOCK = topics.CLOCK

# Lockstep streams: reliable with room for a burst, so no step is ever lost between nodes.
# Nodes listen to them with STEP_QOS.
STEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Every step stream is published with STEP_HISTORY_QOS: the publisher also keeps its last
# STEP_HISTORY messages, for a late listener that asks for them (the recorder and the learner
# do: a bag or a replay holds a fast lockstep graph's first steps even when discovery matched
# them only after those) and for a reliable listener that does not keep up. The lockstep nodes
# pace each other, but a listener outside the loop does not pace the graph: a reliable KEEP_LAST
# writer drops its oldest sample unacknowledged when its history is full, and a learner on a
# loaded CPU lost steps with 100. Listeners with STEP_QOS match it too and get no history.
STEP_HISTORY = 1000
STEP_HISTORY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=STEP_HISTORY,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# Episode events are latched, so that a node started mid-episode learns where the graph is, and
# deep enough that an END, followed at once by the next START, is never overwritten unread.
EPISODE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def declare_config(node, config, prefix: str = "", only=None):
    """Declare one ROS parameter per field of a config dataclass (``only``: those named), each
    name after ``prefix`` (e.g. "search."); return the config they give. A tuple field takes an
    array (an empty default: a string array) and gets a tuple."""
    import dataclasses

    from rclpy.parameter import Parameter

    values = {}
    for field in dataclasses.fields(config):
        if only is not None and field.name not in only:
            continue
        default = getattr(config, field.name)
        # declared by type: an empty list default would make it a byte array
        declared = Parameter.Type.STRING_ARRAY if default == () else default
        value = node.declare_parameter(prefix + field.name, declared).value
        values[field.name] = tuple(value or ()) if isinstance(default, tuple) else value
    return dataclasses.replace(config, **values)


def config_with_parameters(config, parameters):
    """`config` with the values of rclpy Parameters whose names are fields; unknown names raise."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(config)}
    changes = {}
    for parameter in parameters:
        if parameter.name not in names:
            raise ValueError(f"unknown parameter '{parameter.name}'")
        changes[parameter.name] = parameter.value
    return dataclasses.replace(config, **changes)


def run_node(name, make_node, startup_errors=(), args=None, parameters=(), summary=""):
    """The main of a node: init, build, spin until Ctrl-C or shutdown, clean up.

    ``--help`` (before any ``--ros-args``) prints ``summary`` and the node's ``parameters``
    (``piano_graph.parameters.ParameterDoc``) and exits without starting ROS. An error of
    `startup_errors` while building (bad parameters, a missing file) prints one line naming
    the node and the problem and exits with status 2, instead of a traceback.
    """
    argv = sys.argv if args is None else args
    if wants_help(argv):
        print(help_text(name, summary, parameters), end="")
        raise SystemExit(0)
    rclpy.init(args=args)
    try:
        node = make_node()
    except startup_errors as error:
        print(f"{name}: {error}", flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    try:
        # Ctrl-C between building the node and spinning shuts the context down first, and
        # rclpy then fails to create an executor on it: a normal end, not a crash.
        if rclpy.ok():
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()

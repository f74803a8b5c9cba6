"""The score node: publishes the lookahead goal window of every step of the piece.

lockstep: answers the sim's KeyboardState of (episode, step) with the GoalWindow of that step.
realtime: follows /clock from the start of the episode the sim announced.
A piece set at run time is loaded (and checked) at once and takes effect at the next episode; a
piece that fails to load is refused with the reason, and the last good piece keeps playing.
"""

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from piano_graph import goal_message, ros_graph
from piano_graph.parameters import ParameterDoc, config_parameters
from piano_interfaces.msg import EpisodeEvent, GoalWindow, KeyboardState
from piano_score.config import ScoreConfig, load_trajectory
from piano_score.music import ScoreError

MODES = ("lockstep", "realtime")


MODE = ParameterDoc(
    "mode", "lockstep", "lockstep (answer each KeyboardState) | realtime (follow /clock)."
)


class ScoreNode(Node):
    """Serves the goal windows of one piece."""

    def __init__(self):
        super().__init__("score_node")
        self.declare_parameter(MODE.name, MODE.default)
        self.config = ros_graph.declare_config(self, ScoreConfig())
        self.trajectory = load_trajectory(self.config)  # a bad initial piece stops the node
        self.next_trajectory = self.trajectory
        self.episode = None
        self.episode_start_ns = None
        self.last_published = None
        self.publisher = self.create_publisher(
            GoalWindow, ros_graph.TOPIC_GOAL, ros_graph.STEP_HISTORY_QOS
        )
        self.create_subscription(
            KeyboardState, ros_graph.TOPIC_KEYBOARD, self.on_keyboard, ros_graph.STEP_QOS
        )
        self.create_subscription(
            EpisodeEvent, ros_graph.TOPIC_EPISODE, self.on_episode, ros_graph.EPISODE_QOS
        )
        self.create_subscription(Clock, ros_graph.TOPIC_CLOCK, self.on_clock, 10)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.get_logger().info(
            f"piece '{self.trajectory.name}': {len(self.trajectory)} steps, "
            f"lookahead {self.config.lookahead}, mode {self.mode}"
        )

    @property
    def mode(self):
        return self.get_parameter(MODE.name).value

    def on_set_parameters(self, parameters):
        score_parameters = [p for p in parameters if p.name != MODE.name]
        for parameter in parameters:
            if parameter.name == MODE.name and parameter.value not in MODES:
                return SetParametersResult(successful=False, reason=f"mode must be one of {MODES}")
        if not score_parameters:
            return SetParametersResult(successful=True)
        try:
            config = ros_graph.config_with_parameters(self.config, score_parameters)
            trajectory = load_trajectory(config)
        except (ScoreError, ValueError, TypeError) as error:
            self.get_logger().error(f"refused: {error}; keeping piece '{self.trajectory.name}'")
            return SetParametersResult(successful=False, reason=str(error))
        self.config = config
        self.next_trajectory = trajectory
        self.get_logger().info(
            f"piece '{trajectory.name}' ({len(trajectory)} steps) takes effect at the next episode"
        )
        return SetParametersResult(successful=True, reason="takes effect at the next episode")

    def start_episode(self, episode, start_ns=None):
        self.episode = episode
        self.episode_start_ns = start_ns
        self.last_published = None
        self.trajectory = self.next_trajectory

    def on_episode(self, msg):
        if msg.event == EpisodeEvent.START and msg.episode != self.episode:
            stamp = msg.header.stamp
            self.start_episode(msg.episode, stamp.sec * 1_000_000_000 + stamp.nanosec)

    def on_keyboard(self, msg):
        if self.mode != "lockstep":
            return
        if msg.episode != self.episode:
            self.start_episode(msg.episode)
        self.publish_step(msg.step, msg.header.stamp)

    def on_clock(self, msg):
        if self.mode != "realtime" or self.episode_start_ns is None:
            return
        now_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        step = int((now_ns - self.episode_start_ns) / (self.config.control_timestep * 1e9) + 1e-6)
        if step >= 0 and step != self.last_published:
            self.publish_step(step, msg.clock)

    def publish_step(self, step, stamp):
        msg = goal_message.goal_window_message(
            self.trajectory, self.episode or 0, step, self.config.lookahead
        )
        msg.header.stamp = stamp
        self.publisher.publish(msg)
        self.last_published = step


def main(args=None):
    ros_graph.run_node(
        "score_node",
        ScoreNode,
        (ScoreError,),
        args,
        parameters=[MODE, *config_parameters(ScoreConfig())],
        summary=__doc__,
    )


if __name__ == "__main__":
    main()

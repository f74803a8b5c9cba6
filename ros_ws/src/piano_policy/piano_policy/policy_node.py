"""The policy node: an actor network that plays the piano graph.

It joins the sim's state and the score's goal of each (episode, step) into the env's own
observation (piano_sim.observation.build_observation), runs the actor and publishes the
HandCommand of that step in actuator units. `ros2 param set /policy_node checkpoint PATH`
swaps the network between two steps; a checkpoint that does not load, or is of another
architecture or observation size, is refused with the reason and the current network keeps
playing. With `follow` set, it loads each checkpoint path announced on that topic.
"""

import dataclasses

import numpy as np
import torch
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from piano_graph import goal_message, ros_graph
from piano_graph.joining import is_restart
from piano_graph.parameters import config_parameters
from piano_graph.player_topics import create_player_endpoints
from piano_interfaces.msg import HandCommand, RewardTerms
from piano_policy.checkpoint import CheckpointError
from piano_policy.graph_state import ObservationJoiner
from piano_policy.layout import ObservationLayout
from piano_policy.networks import NetworkConfig
from piano_policy.policy import Policy
from piano_sim.actions import canonical_to_actuator
from piano_sim.hands import joint_names
from piano_sim.observation import flatten_observation, observation_space
from piano_sim.physics import ctrl_range
from piano_sim.scene import SceneConfig


@dataclasses.dataclass(frozen=True)
class PolicyNodeConfig:
    """Options of the policy node; one ROS parameter each."""

    checkpoint: str = ""
    """The checkpoint to play; empty: a freshly initialised network (says so)."""
    deterministic: bool = True
    """Act with tanh(mean); otherwise sample, seeded by `seed`."""
    seed: int = 0
    """Seeds a fresh network and the sampling generator."""
    encoder: str = "rnn"
    """The encoder of a fresh network (mlp, rnn, gru, lstm, attention)."""
    lookahead: int = 10
    """L of a fresh network's observation."""
    action_reward_observation: bool = False
    """A fresh network also observes the previous command and reward."""
    reduced_action_space: bool = False
    """The sim's action space (must match the sim node's)."""
    follow: str = ""
    """A std_msgs/String topic of checkpoint paths to load as they come (e.g. the learner's)."""


RUNTIME_PARAMETERS = {"checkpoint", "deterministic"}


class PolicyNode(Node):
    """Plays the graph with an actor network."""

    def __init__(self):
        super().__init__("policy_node")
        self.config = ros_graph.declare_config(self, PolicyNodeConfig())
        scene = SceneConfig(reduced_action_space=self.config.reduced_action_space)
        self.ctrl_range = ctrl_range(scene)
        names = joint_names(self.config.reduced_action_space)
        if self.config.checkpoint:
            self.policy = Policy.from_checkpoint(self.config.checkpoint)
            self.get_logger().info(f"playing {self.config.checkpoint}")
        else:
            space = observation_space(
                self.config.lookahead,
                len(names) // 2,
                self.ctrl_range if self.config.action_reward_observation else None,
            )
            network = NetworkConfig(encoder=self.config.encoder)
            self.policy = Policy.fresh(
                ObservationLayout.from_space(space), network, self.config.seed
            )
            self.get_logger().warn(
                f"no checkpoint: playing a freshly initialised {self.config.encoder} network "
                f"(seed {self.config.seed}); set the checkpoint parameter to play a trained one"
            )
        # every later checkpoint must read the observations this one reads
        self.expected_layout = self.policy.layout
        self.expected_network = self.policy.network
        self.joiner = ObservationJoiner(
            names, "action" in dict(self.policy.layout.parts), len(self.ctrl_range)
        )
        self.generator = torch.Generator().manual_seed(self.config.seed)
        self.last_answer = None
        self.publisher = create_player_endpoints(
            self, self.on_joints, self.on_keyboard, self.on_goal
        )
        self.create_subscription(
            RewardTerms, ros_graph.TOPIC_REWARD, self.on_reward, ros_graph.STEP_QOS
        )
        if self.config.follow:
            self.create_subscription(String, self.config.follow, self.on_announced, 10)
        self.add_on_set_parameters_callback(self.on_set_parameters)

    # Checkpoints.

    def load(self, path):
        """The policy of `path`, of the architecture and observations this node started with."""
        return Policy.from_checkpoint(
            path, layout=self.expected_layout, network=self.expected_network
        )

    def on_set_parameters(self, parameters):
        fixed = {f.name for f in dataclasses.fields(PolicyNodeConfig)} - RUNTIME_PARAMETERS
        for parameter in parameters:
            if parameter.name in fixed:
                return SetParametersResult(
                    successful=False, reason=f"{parameter.name} is fixed at start"
                )
        for parameter in parameters:
            if parameter.name != "checkpoint":
                continue
            try:
                policy = self.load(parameter.value)
            except CheckpointError as error:
                self.get_logger().error(f"refused, the current network keeps playing: {error}")
                return SetParametersResult(successful=False, reason=str(error))
            self.policy = policy  # callbacks run one at a time: this lands between two steps
            self.get_logger().info(f"now playing {parameter.value}")
        return SetParametersResult(successful=True)

    def on_announced(self, msg):
        result = self.set_parameters([Parameter("checkpoint", value=msg.data)])[0]
        if not result.successful:
            self.get_logger().error(f"announced checkpoint {msg.data} not loaded: {result.reason}")

    # The graph.

    def on_joints(self, msg):
        self.joiner.add_joint_state(msg)
        self.answer()

    def is_answered(self, msg):
        last = self.last_answer
        return last is not None and (last.episode, last.step) == (msg.episode, msg.step)

    def on_keyboard(self, msg):
        if self.is_answered(msg):  # the sim published the state again: it missed our answer
            self.publisher.publish(self.last_answer)
            return
        if is_restart(self.last_answer, msg):
            self.last_answer = None  # a new sim: its states are new, whatever their step
        self.joiner.add_keyboard(msg)
        self.answer()

    def on_goal(self, msg):
        # the state after the last step only closes the episode: nothing to act on
        if self.is_answered(msg) or msg.step >= msg.num_steps:
            return
        try:
            self.joiner.add_goal(msg, goal_message.goal_window_arrays(msg))
        except ValueError as error:
            self.get_logger().error(f"goal rejected: {error}")
            return
        self.answer()

    def on_reward(self, msg):
        self.joiner.add_reward(msg)
        self.answer()

    def answer(self):
        for episode, step, observation in self.joiner.ready():
            if "fingering" not in dict(self.policy.layout.parts):
                # a policy of an unfingered piece: RoboPianist's observation has no fingering
                observation.pop("fingering", None)
            flat = flatten_observation(observation)
            deterministic = self.get_parameter("deterministic").value
            action = self.policy.act(
                flat, deterministic, None if deterministic else self.generator
            )
            command = canonical_to_actuator(np.asarray(action, dtype=np.float64), self.ctrl_range)
            msg = HandCommand(episode=episode, step=step, position=command.tolist())
            self.publisher.publish(msg)
            self.joiner.last_command[episode] = command
            self.last_answer = msg


def main(args=None):
    # batch-1 inference gains nothing from threads, and they contend with the sim's cores
    torch.set_num_threads(1)
    ros_graph.run_node(
        "policy_node",
        PolicyNode,
        (CheckpointError,),
        args,
        parameters=config_parameters(PolicyNodeConfig()),
        summary=__doc__,
    )


if __name__ == "__main__":
    main()

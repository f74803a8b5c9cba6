"""The policy node: an actor network that plays the piano graph.

It joins the sim's state and the score's goal of each (episode, step) into the env's own
observation (piano_sim.observation.build_observation), runs the actor and publishes the
HandCommand of that step in actuator units. `ros2 param set /policy_node checkpoint PATH`
swaps the network between two steps; a checkpoint that does not load, or is of another
architecture, observation layout or action size, is refused with the reason and the current
network keeps playing. A checkpoint given at start-up is checked against the graph its
parameters describe (lookahead, reduced_action_space, action_reward_observation) in the same
way; refused, a freshly initialised network plays. With `follow` set, it loads each checkpoint
path announced on that topic. With `hold_topic` set, it holds its commands back while the last
std_msgs/Bool on that topic is True (the lockstep sim waits) and sends them once it is False.

A residual checkpoint (``piano_policy.residual``) corrects the IK expert: the node plans the
piece its ``score.*`` parameters name (the score node's settings: ``score.piece`` ...) as the
expert node does, and plays the expert's command at the step and the joint positions of the
JointState, corrected by the network, exactly as the residual plays in-process. Residual and plain
checkpoints of one architecture swap into each other.
"""

import dataclasses

import numpy as np
import torch
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Bool, String

from piano_graph import goal_message, ros_graph
from piano_graph.joining import is_restart
from piano_graph.parameters import config_parameters
from piano_graph.player_topics import create_player_endpoints
from piano_interfaces.msg import HandCommand, RewardTerms
from piano_policy.checkpoint import CheckpointError
from piano_policy.config import ConfigError
from piano_policy.graph_state import ObservationJoiner
from piano_policy.layout import ObservationLayout
from piano_policy.networks import NetworkConfig
from piano_policy.policy import Policy
from piano_policy.residual import ExpertBase, corrected_command
from piano_score.config import ScoreConfig, load_trajectory
from piano_score.music import ScoreError
from piano_sim.actions import canonical_to_actuator
from piano_sim.hands import joint_names
from piano_sim.observation import flatten_observation, observation_space
from piano_sim.physics import PianoPhysics, ctrl_range
from piano_sim.scene import SceneConfig

# the score node's settings a residual's expert plans the piece with (the lookahead is the node's)
SCORE_FIELDS = tuple(f.name for f in dataclasses.fields(ScoreConfig) if f.name != "lookahead")


@dataclasses.dataclass(frozen=True)
class PolicyNodeConfig:
    """Options of the policy node; one ROS parameter each."""

    checkpoint: str = ""
    """The checkpoint to play; empty, or refused: a freshly initialised network (says so)."""
    deterministic: bool = True
    """Act with tanh(mean); otherwise sample, seeded by `seed`."""
    seed: int = 0
    """Seeds a fresh network and the sampling generator."""
    encoder: str = "rnn"
    """The encoder of a fresh network (mlp, rnn, gru, lstm, attention)."""
    lookahead: int = 10
    """L of the score node's goal windows; a checkpoint of another L is refused."""
    action_reward_observation: bool = False
    """The observation includes the previous command and reward (a checkpoint's must too)."""
    reduced_action_space: bool = False
    """The sim's action space (must match the sim node's; a checkpoint's must too)."""
    follow: str = ""
    """A std_msgs/String topic of checkpoint paths to load as they come (e.g. the learner's)."""
    hold_topic: str = ""
    """A std_msgs/Bool topic: no command goes out while its last value is True, nor before its
    first value (the holder's word may come after the first states); empty: none."""

    def __post_init__(self):
        if self.lookahead < 0:
            raise ConfigError(f"lookahead must be >= 0, got {self.lookahead}")
        NetworkConfig(encoder=self.encoder)  # raises ConfigError for an unknown encoder


RUNTIME_PARAMETERS = {"checkpoint", "deterministic"}


class PolicyNode(Node):
    """Plays the graph with an actor network."""

    def __init__(self):
        super().__init__("policy_node")
        self.config = ros_graph.declare_config(self, PolicyNodeConfig())
        score = ros_graph.declare_config(self, ScoreConfig(), "score.", SCORE_FIELDS)
        self.score_config = dataclasses.replace(score, lookahead=self.config.lookahead)
        self.scene = SceneConfig(reduced_action_space=self.config.reduced_action_space)
        self.ctrl_range = ctrl_range(self.scene)
        self.joint_names = names = joint_names(self.config.reduced_action_space)
        self.plans = {}  # the expert of each forearm plan a residual corrects, made once
        ranges = self.ctrl_range if self.config.action_reward_observation else None
        # the graph's observation, with the fingering part or without (a piece that has none)
        self.layouts = tuple(
            ObservationLayout.from_space(
                observation_space(self.config.lookahead, len(names) // 2, ranges, fingering)
            )
            for fingering in (True, False)
        )
        self.expected_network = None  # any architecture, until one plays
        self.policy, self.base = None, None
        if self.config.checkpoint:
            try:
                self.policy, self.base = self.load(self.config.checkpoint)
                self.get_logger().info(f"playing {self.describe(self.config.checkpoint)}")
            except CheckpointError as error:
                self.get_logger().error(f"checkpoint refused: {error}")
        if self.policy is None:
            network = NetworkConfig(encoder=self.config.encoder)
            self.policy = Policy.fresh(
                self.layouts[0], network, self.config.seed, len(self.ctrl_range)
            )
            self.get_logger().warn(
                f"{'instead' if self.config.checkpoint else 'no checkpoint'}: playing a freshly "
                f"initialised {self.config.encoder} network "
                f"(seed {self.config.seed}); set the checkpoint parameter to play a trained one"
            )
        # every later checkpoint must read the observations this one reads
        self.layouts = (self.policy.layout,)
        self.expected_network = self.policy.network
        self.joiner = ObservationJoiner(
            names, "action" in dict(self.policy.layout.parts), len(self.ctrl_range)
        )
        self.generator = torch.Generator().manual_seed(self.config.seed)
        self.last_answer = None
        self.warned_episodes = set()
        # Held until the topic's first word: discovery may bring the latched hold after the
        # sim's first states, and a command that slips out then breaks the hold.
        self.holding = bool(self.config.hold_topic)
        self.held = []  # commands answered while holding, in order
        self.publisher = create_player_endpoints(
            self, self.on_joints, self.on_keyboard, self.on_goal
        )
        self.create_subscription(
            RewardTerms, ros_graph.TOPIC_REWARD, self.on_reward, ros_graph.STEP_QOS
        )
        if self.config.follow:
            self.create_subscription(String, self.config.follow, self.on_announced, 10)
        if self.config.hold_topic:
            self.create_subscription(
                Bool, self.config.hold_topic, self.on_hold, ros_graph.EPISODE_QOS
            )
            self.get_logger().info(f"holding the commands until {self.config.hold_topic} says")
        self.add_on_set_parameters_callback(self.on_set_parameters)

    # Checkpoints.

    def load(self, path):
        """(policy, the expert it corrects or None) of `path`, if it reads the graph's
        observations, acts on its actuators and is of the architecture of the network playing
        (any, at start-up); a residual's expert is planned here.

        Raises:
            CheckpointError: it does not load, or does not fit.
        """
        policy = Policy.from_checkpoint(
            path, network=self.expected_network, action_dim=len(self.ctrl_range)
        )
        if policy.layout not in self.layouts:
            either = " (or without fingering)" if len(self.layouts) > 1 else ""
            raise CheckpointError(
                f"{path} is for observations of {policy.layout.describe()}, but the graph's "
                f"have {self.layouts[0].describe()}{either} (lookahead {self.config.lookahead}, "
                f"reduced_action_space "
                f"{self.config.reduced_action_space}, action_reward_observation "
                f"{self.config.action_reward_observation})"
            )
        return policy, self.expert_base(policy, path)

    def expert_base(self, policy, path):
        """The expert a residual policy corrects (None for a plain one), planned once per set of
        forearm offsets.

        Raises:
            CheckpointError: the piece does not load, or the residual is of another piece.
        """
        residual = policy.residual
        if residual is None:
            return None
        offsets = residual.forearm_offsets
        key = None if offsets is None else offsets.tobytes()
        if key not in self.plans:
            try:
                physics = PianoPhysics(self.scene)
                if physics.joint_names != tuple(self.joint_names):
                    raise ConfigError("the scene's joints are not in the graph's order")
                trajectory = load_trajectory(self.score_config)
                self.plans[key] = ExpertBase(trajectory, physics, offsets)
            except (ScoreError, ConfigError, ValueError) as error:
                raise CheckpointError(f"{path} is a residual player: {error}") from None
        return self.plans[key]

    def describe(self, path) -> str:
        """What plays: the checkpoint, and the expert a residual corrects."""
        residual = self.policy.residual
        if residual is None:
            return str(path)
        expert = "plan" if residual.forearm_offsets is None else "searched forearms"
        return (
            f"{path} (residual, scale {residual.scale:g}, correcting the expert's {expert} of "
            f"'{self.score_config.piece}')"
        )

    def on_set_parameters(self, parameters):
        fixed = {f.name for f in dataclasses.fields(PolicyNodeConfig)} - RUNTIME_PARAMETERS
        fixed |= {"score." + name for name in SCORE_FIELDS}
        for parameter in parameters:
            if parameter.name in fixed:
                return SetParametersResult(
                    successful=False, reason=f"{parameter.name} is fixed at start"
                )
        for parameter in parameters:
            if parameter.name != "checkpoint":
                continue
            try:
                policy, base = self.load(parameter.value)
            except CheckpointError as error:
                self.get_logger().error(f"refused, the current network keeps playing: {error}")
                return SetParametersResult(successful=False, reason=str(error))
            # callbacks run one at a time: this lands between two steps
            self.policy, self.base = policy, base
            self.get_logger().info(f"now playing {self.describe(parameter.value)}")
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
            if not self.holding:  # (a held answer goes out with the others)
                self.publisher.publish(self.last_answer)
            return
        if is_restart(self.last_answer, msg):
            self.last_answer = None  # a new sim: its states are new, whatever their step
            self.held.clear()
        self.joiner.add_keyboard(msg)
        self.answer()

    def on_goal(self, msg):
        # the state after the last step only closes the episode: nothing to act on
        if self.is_answered(msg) or msg.step >= msg.num_steps:
            return
        if msg.lookahead != self.config.lookahead:
            if msg.episode not in self.warned_episodes:
                self.warned_episodes.add(msg.episode)
                self.get_logger().error(
                    f"episode {msg.episode}: the score node's goals have lookahead "
                    f"{msg.lookahead}, this node's is {self.config.lookahead}: not answered; "
                    "start it with the score node's lookahead (and a checkpoint of it)"
                )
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

    def on_hold(self, msg):
        self.holding = msg.data
        if not self.holding:
            for command in self.held:
                self.publisher.publish(command)
            self.held.clear()

    def answer(self):
        for episode, step, observation, joints in self.joiner.ready():
            if "fingering" not in dict(self.policy.layout.parts):
                # a policy of an unfingered piece: RoboPianist's observation has no fingering
                observation.pop("fingering", None)
            flat = flatten_observation(observation)
            deterministic = self.get_parameter("deterministic").value
            action = self.policy.act(
                flat, deterministic, None if deterministic else self.generator
            )
            if self.base is None:
                command = canonical_to_actuator(np.asarray(action, np.float64), self.ctrl_range)
            else:
                expert = self.base.command(step, joints)
                scale = self.policy.residual.scale
                command = corrected_command(expert, action, scale, self.ctrl_range)
            msg = HandCommand(episode=episode, step=step, position=command.tolist())
            if self.holding:
                self.held.append(msg)
            else:
                self.publisher.publish(msg)
            self.joiner.last_command[episode] = command
            self.last_answer = msg


def main(args=None):
    # batch-1 inference gains nothing from threads, and they contend with the sim's cores
    torch.set_num_threads(1)
    ros_graph.run_node(
        "policy_node",
        PolicyNode,
        (ConfigError,),
        args,
        parameters=[
            *config_parameters(PolicyNodeConfig()),
            *config_parameters(ScoreConfig(), "score.", SCORE_FIELDS),
        ],
        summary=__doc__,
    )


if __name__ == "__main__":
    main()

"""The learner node: DroQ from the graph's recorded transitions, and optionally its live ones.

Transitions come from rosbag2 MCAP bags of the graph's topics (the `bags` parameter) and, with
`live`, from the topics as the graph plays; both go through the same TransitionAssembler.
Updates run on a timer so the node stays responsive. Every `checkpoint_interval` updates it
writes a policy checkpoint (atomically) and announces its path on `piano/checkpoint`, which a
policy node started with `-p follow:=/piano/checkpoint` loads as it comes.

With `demonstrations` (bags of an expert's performances, in a replay of their own), the node
first makes `bc_updates` behaviour-cloning updates on them (checkpointed when done), then takes
`demo_ratio` of each DroQ batch from them and the rest from the graph's transitions; the
DroQ parameter `bc_weight` (with a low `initial_temperature`) keeps the actor near them.
"""

import dataclasses
from pathlib import Path

import numpy as np
import torch
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from piano_eval.bag import BagError
from piano_graph import ros_graph
from piano_graph.parameters import ParameterDoc, config_parameters
from piano_interfaces.msg import EpisodeEvent, GoalWindow, HandCommand, KeyboardState, RewardTerms
from piano_policy.droq import DroQ, DroQConfig
from piano_policy.layout import ObservationLayout
from piano_policy.networks import NetworkConfig
from piano_policy.replay import ReplayBuffer, sample_mixed
from piano_policy.train import resolve_device
from piano_policy.transitions import STREAMS, TransitionAssembler, load_bag, load_demonstrations
from piano_sim.hands import joint_names
from piano_sim.observation import observation_space
from piano_sim.physics import ctrl_range
from piano_sim.scene import SceneConfig

TOPIC_CHECKPOINT = f"{ros_graph.NAMESPACE}/checkpoint"
# The announcements are latched like the episode events, for a listener that matches late (a
# recorder takes them; the first comes right after cloning, at start-up). A following policy
# node listens VOLATILE: it takes the checkpoints announced after it started.
CHECKPOINT_QOS = ros_graph.EPISODE_QOS
MESSAGE_TYPES = (JointState, KeyboardState, GoalWindow, HandCommand, RewardTerms, EpisodeEvent)


def type_name(msg_type) -> str:
    """`pkg/msg/Type` of a generated message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """Options of the learner node; one ROS parameter each (and `bags`, a string array)."""

    out: str = "runs/learner"
    """Directory of the checkpoints."""
    live: bool = False
    """Also learn from the live topics of the graph."""
    max_updates: int = 0
    """Stop after this many updates (0: never); without `live` the node then exits."""
    checkpoint_interval: int = 1000
    """Updates between checkpoints."""
    warmup: int = 256
    """Transitions in the replay before the first update."""
    updates_per_tick: int = 10
    """DroQ updates per timer tick (each utd_ratio critic steps and one actor step; the node
    handles messages between ticks)."""
    capacity: int = 1_000_000
    """Replay capacity in transitions."""
    seed: int = 0
    """Seeds the networks, the updates and the replay sampling."""
    encoder: str = "rnn"
    """mlp | rnn | gru | lstm | attention."""
    lookahead: int = 10
    """L of the observation (must match the score node's)."""
    reduced_action_space: bool = False
    """The sim's action space (must match the sim node's)."""
    device: str = "auto"
    """auto (CUDA when present) | cpu | cuda."""
    bc_updates: int = 2000
    """Behaviour-cloning updates on the `demonstrations` before DroQ's."""
    demo_ratio: float = 0.5
    """Share of each DroQ batch drawn from the `demonstrations`."""


BAGS = ParameterDoc("bags", [], "rosbag2 MCAP bags of the graph's topics to learn from")
DEMONSTRATIONS = ParameterDoc(
    "demonstrations", [], "bags of an expert's performances, in a replay of their own"
)


class LearnerNode(Node):
    """Trains DroQ from recorded and live transitions."""

    def __init__(self):
        super().__init__("learner_node")
        self.config = ros_graph.declare_config(self, LearnerConfig())
        self.droq_config = ros_graph.declare_config(self, DroQConfig())
        # declared by type: an empty list default would make it a byte array
        bags = self.declare_parameter(BAGS.name, Parameter.Type.STRING_ARRAY).value or []
        demonstrations = (
            self.declare_parameter(DEMONSTRATIONS.name, Parameter.Type.STRING_ARRAY).value or []
        )
        config = self.config
        if not 0.0 <= config.demo_ratio <= 1.0 or config.bc_updates < 0:
            raise ValueError(
                f"demo_ratio must be in [0, 1] and bc_updates >= 0, got {config.demo_ratio} "
                f"and {config.bc_updates}"
            )
        names = joint_names(config.reduced_action_space)
        ranges = ctrl_range(SceneConfig(reduced_action_space=config.reduced_action_space))
        layout = ObservationLayout.from_space(observation_space(config.lookahead, len(names) // 2))
        device = resolve_device(config.device)
        self.agent = DroQ(
            layout, len(ranges), NetworkConfig(encoder=config.encoder), self.droq_config,
            config.seed, device,
        )  # fmt: skip
        self.replay = ReplayBuffer(layout, len(ranges), config.capacity)
        self.assembler = TransitionAssembler(self.replay, names, ranges)
        self.namespace = self.resolve_topic_name(ros_graph.NAMESPACE)
        self.demonstrations = None
        if demonstrations:
            self.demonstrations, loaded = load_demonstrations(
                demonstrations, layout, names, ranges, config.capacity, self.namespace
            )
            for bag, added, damage in loaded:
                self._report_bag(f"demonstration {bag}", added, damage)
        self.rng = np.random.default_rng(config.seed)
        self.updates = 0
        self.bc_updates = 0
        self.announcer = self.create_publisher(String, TOPIC_CHECKPOINT, CHECKPOINT_QOS)
        for bag in bags:
            self.load_bag(bag)
        if config.live:
            classes = {type_name(msg_type): msg_type for msg_type in MESSAGE_TYPES}
            for name, (kind, method) in STREAMS.items():
                msg_type = classes[kind]
                qos = ros_graph.EPISODE_QOS if msg_type is EpisodeEvent else ros_graph.STEP_QOS
                topic = f"{ros_graph.NAMESPACE}/{name}"
                self.create_subscription(msg_type, topic, getattr(self.assembler, method), qos)
        self.timer = self.create_timer(0.001, self.train)
        self.get_logger().info(
            f"{self.assembler.transitions} transitions from {len(bags)} bag(s); "
            f"{f'{len(self.demonstrations)} demonstrated; ' if self.demonstrations else ''}"
            f"{'learning live too; ' if config.live else ''}{config.encoder} DroQ on {device}, "
            f"checkpoints in {config.out}"
        )

    def load_bag(self, bag):
        """Feeds the transitions of a bag of this graph (its topics under the node's namespace)."""
        self._report_bag(bag, *load_bag(bag, self.assembler, self.namespace))

    def _report_bag(self, name, added, damage):
        if damage:
            self.get_logger().warn(f"{name}: {damage}; learning from the readable part")
        self.get_logger().info(f"{name}: {added} transitions")

    def train(self):
        config = self.config
        if self.demonstrations is not None and self.bc_updates < config.bc_updates:
            self.pretrain()
            return
        if len(self.replay) < config.warmup:
            return
        for _ in range(config.updates_per_tick):
            if config.max_updates and self.updates >= config.max_updates:
                break
            samples = [self.sample() for _ in range(self.droq_config.utd_ratio)]
            batches = [self.agent.batch(vars(batch)) for batch, _ in samples]
            self.agent.update(batches, samples[-1][1])
            self.updates += 1
            if self.updates % config.checkpoint_interval == 0:
                self.save_checkpoint()
        if config.max_updates and self.updates >= config.max_updates:
            if self.updates % config.checkpoint_interval:
                self.save_checkpoint()
            self.timer.cancel()
            self.get_logger().info(f"{self.updates} updates done")
            if not config.live:
                self.context.try_shutdown()  # ends spin: nothing more to learn from

    def pretrain(self):
        """Behaviour-cloning updates on the demonstrations; a checkpoint when they are done."""
        count = min(self.config.updates_per_tick, self.config.bc_updates - self.bc_updates)
        for _ in range(count):
            batch = self.demonstrations.sample(self.droq_config.batch_size, self.rng)
            info = self.agent.pretrain(self.agent.batch(vars(batch)))
            self.bc_updates += 1
        if self.bc_updates == self.config.bc_updates:
            self.get_logger().info(
                f"{self.bc_updates} behaviour-cloning updates done (loss "
                f"{float(info['bc_loss']):.4f})"
            )
            self.save_checkpoint()

    def sample(self):
        """A DroQ batch, demo_ratio of it (its first rows, counted by the int returned with it)
        from the demonstrations when there are some."""
        size, ratio = self.droq_config.batch_size, self.config.demo_ratio
        return sample_mixed(self.replay, self.demonstrations, size, ratio, self.rng)

    def save_checkpoint(self):
        directory = Path(self.config.out) / "checkpoints"
        path = directory / f"update_{self.updates:08d}.pt"
        self.agent.policy.save(path)
        self.agent.policy.save(directory / "last.pt")
        self.announcer.publish(String(data=str(path.resolve())))
        self.get_logger().info(f"checkpoint {path} ({len(self.replay)} transitions)")


def main(args=None):
    torch.set_num_threads(1)  # the sim and the other nodes need the other cores
    ros_graph.run_node(
        "learner_node",
        LearnerNode,
        (BagError, ValueError),
        args,
        parameters=[
            *config_parameters(LearnerConfig()),
            *config_parameters(DroQConfig()),
            BAGS,
            DEMONSTRATIONS,
        ],
        summary=__doc__,
    )


if __name__ == "__main__":
    main()

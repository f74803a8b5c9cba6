"""The learner node: DroQ from recorded performances and from live graphs.

Each source of transitions has a replay stream of its own: every bag of `bags` (rosbag2 MCAP
bags of the graph's topics under this node's namespace), and every live graph: those of
`graphs` (namespaces, e.g. [/g0,/g1], each of a sim, a score and a policy node, on this machine
or any other of the ROS domain), or with `live` and no `graphs`, the graph in this node's
namespace. The executor only assembles transitions; the updates run in a thread of their own
(piano_policy.learner), so every live step reaches the replay. Every `checkpoint_interval`
updates it writes `out/checkpoints/update_N.pt` (and `last.pt`) and announces the path on
`piano/checkpoint`, which a policy node started with `-p follow:=/piano/checkpoint` loads.

With `samples_per_insert` K the graphs keep K updates per stored transition: the node
publishes True on /piano/learner/hold when the learner has fallen `rate_tolerance` updates
behind, and False once it has caught up (policy nodes with `hold_topic` hold their commands
meanwhile); the learner waits when it runs ahead. Every `report_interval` seconds it logs each
source's counters (published, received, stored, dropped) and how far the updates are behind.

With `demonstrations` (bags of an expert's performances, in a replay of their own), it first
makes `bc_updates` behaviour-cloning updates on them (checkpointed when done), then takes
`demo_ratio` of each DroQ batch from them; the DroQ parameter `bc_weight` (with a low
`initial_temperature`) keeps the actor near them.
"""

import dataclasses
import time
from pathlib import Path

import torch
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from torch.utils.tensorboard import SummaryWriter

from piano_eval.bag import BagError
from piano_graph import ros_graph
from piano_graph.parameters import config_parameters
from piano_interfaces.msg import EpisodeEvent, GoalWindow, HandCommand, KeyboardState, RewardTerms
from piano_policy.droq import DroQConfig
from piano_policy.layout import ObservationLayout
from piano_policy.learner import Learner, LearnerConfig, LearnerWorker, RateLimiter
from piano_policy.networks import NetworkConfig
from piano_policy.transitions import KEPT_STEPS, STREAMS
from piano_sim.hands import joint_names
from piano_sim.observation import observation_space
from piano_sim.physics import ctrl_range
from piano_sim.scene import SceneConfig

TOPIC_CHECKPOINT = f"{ros_graph.NAMESPACE}/checkpoint"
# The announcements are latched like the episode events, for a listener that matches late (a
# recorder takes them; the first comes right after cloning, at start-up). A following policy
# node listens VOLATILE: it takes the checkpoints announced after it started.
CHECKPOINT_QOS = ros_graph.EPISODE_QOS
# One learner for all graphs, so the hold is absolute; latched, for a policy node that starts
# while the graphs hold.
TOPIC_HOLD = f"/{ros_graph.NAMESPACE}/learner/hold"
HOLD_QOS = ros_graph.EPISODE_QOS
# The live step streams: reliable, and deep enough that DDS takes every message of several
# graphs while the executor is behind (a loaded CPU, updates holding the GIL; STEP_QOS's 100
# lost steps in bursts of two graphs after a hold was released); transient local, so a stream
# matched after the graph's first steps (the policy node does not wait for the learner) still
# delivers them from its publisher's history.
LIVE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=KEPT_STEPS,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
MESSAGE_TYPES = {
    f"{t.__module__.split('.')[0]}/msg/{t.__name__}": t
    for t in (JointState, KeyboardState, GoalWindow, HandCommand, RewardTerms, EpisodeEvent)
}
METRICS = (
    "updates",
    "transitions",
    "published",
    "dropped",
    "critic_loss",
    "actor_loss",
    "temperature",
    "entropy",
    "q",
    "updates_per_second",
)


@dataclasses.dataclass(frozen=True)
class LearnerNodeConfig:
    """The node's sources and schedule; one ROS parameter each (the learner's own options are
    piano_policy.learner.LearnerConfig's, shared with train)."""

    bags: tuple[str, ...] = ()
    """rosbag2 MCAP bags of the graph's topics to learn from, each a source of its own"""
    live: bool = False
    """Also learn from the graph in this node's namespace as it plays (without `graphs`)."""
    graphs: tuple[str, ...] = ()
    """Namespaces of live graphs to learn from (e.g. [/g0,/g1]), each a source of its own."""
    max_updates: int = 0
    """Stop after this many updates (0: never); the node then exits."""
    samples_per_insert: float = 0.0
    """Updates per stored transition the graphs are held to (0: off, learn as fast as it can)."""
    rate_tolerance: float = 10.0
    """Updates the learner may fall behind (or run ahead of) samples_per_insert."""
    report_interval: float = 10.0
    """Seconds between the counters' log line (and a metrics row)."""
    lookahead: int = 10
    """L of the observation (must match the score node's)."""
    reduced_action_space: bool = False
    """The sim's action space (must match the sim node's)."""

    def __post_init__(self):
        if self.max_updates < 0 or self.report_interval <= 0 or self.samples_per_insert < 0:
            raise ValueError(
                "max_updates and samples_per_insert must be >= 0 and report_interval > 0, got "
                f"{self.max_updates}, {self.samples_per_insert} and {self.report_interval}"
            )


class LearnerNode(Node):
    """Feeds a Learner from bags and live graphs; its worker thread makes the updates."""

    def __init__(self):
        super().__init__("learner_node")
        config = ros_graph.declare_config(self, LearnerConfig())
        self.options = options = ros_graph.declare_config(self, LearnerNodeConfig())
        network = ros_graph.declare_config(self, NetworkConfig())
        droq = ros_graph.declare_config(self, DroQConfig())
        names = joint_names(options.reduced_action_space)
        ranges = ctrl_range(SceneConfig(reduced_action_space=options.reduced_action_space))
        space = observation_space(options.lookahead, len(names) // 2)
        layout = ObservationLayout.from_space(space)
        namespace = self.resolve_topic_name(ros_graph.NAMESPACE)
        # "": the graph in this node's namespace
        graphs = list(options.graphs) or ([""] if options.live else [])
        self.learner = learner = Learner(
            config, layout, len(ranges), network, droq, len(options.bags) + len(graphs)
        )
        if config.demonstrations:
            for bag, added, damage in learner.load_demonstrations(names, ranges, namespace):
                self._report_bag(f"demonstration {bag}", added, damage)
        for bag in options.bags:
            source = learner.add_source(bag, "bag", names, ranges)
            self._report_bag(bag, *learner.load_bag(source, namespace))
        if not graphs and not learner.ready():
            raise ValueError(
                f"the bags hold {len(learner.replay)} transitions, fewer than warmup "
                f"{config.warmup}: lower warmup, or learn live too (live:=true or graphs:=[...])"
            )
        self.announcer = self.create_publisher(String, TOPIC_CHECKPOINT, CHECKPOINT_QOS)
        learner.on_checkpoint = self._announce
        self.live_sources = []
        for graph in graphs:
            source = learner.add_source(graph or namespace, "graph", names, ranges)
            self.live_sources.append(source)
            prefix = f"{graph}/{ros_graph.NAMESPACE}" if graph else ros_graph.NAMESPACE
            for name, (kind, method) in STREAMS.items():
                msg_type = MESSAGE_TYPES[kind]
                qos = ros_graph.EPISODE_QOS if msg_type is EpisodeEvent else LIVE_QOS
                feed = getattr(source.assembler, method)
                self.create_subscription(msg_type, f"{prefix}/{name}", self._feeder(feed), qos)
        limiter, self.hold = None, None
        if options.samples_per_insert:
            limiter = RateLimiter(
                options.samples_per_insert, config.warmup, options.rate_tolerance
            )
            self.hold = self.create_publisher(Bool, TOPIC_HOLD, HOLD_QOS)
            self.hold.publish(Bool(data=False))
        self.worker = LearnerWorker(
            learner, self.get_logger().info, options.max_updates, bool(graphs), limiter,
            self._publish_hold, options.report_interval,
        )  # fmt: skip
        self.writer = SummaryWriter(str(Path(config.out) / "tensorboard"))
        self.clock = (time.monotonic(), 0)
        self.create_timer(options.report_interval, self.report)
        self.create_timer(0.1, self._check_worker)
        self.get_logger().info(
            f"{learner.describe_sources()}"
            f"{f'; {len(learner.demonstrations)} demonstrated' if learner.demonstrations else ''}"
            f"{f'; learning live from {len(graphs)} graph(s)' if graphs else ''}; "
            f"{network.encoder} DroQ on {learner.device}, checkpoints in {learner.checkpoints}"
        )
        self.worker.start()

    def _feeder(self, feed):
        def on_message(msg):
            feed(msg)
            self.worker.observe()

        return on_message

    def _report_bag(self, name, added, damage):
        if damage:
            self.get_logger().warn(f"{name}: {damage}; learning from the readable part")
        self.get_logger().info(f"{name}: {added} transitions")

    def _announce(self, path: Path):
        self.announcer.publish(String(data=str(path.resolve())))
        self.get_logger().info(f"checkpoint {path} ({len(self.learner.replay)} transitions)")

    def _publish_hold(self, holding: bool):
        self.hold.publish(Bool(data=holding))

    def progress_line(self) -> str:
        """How far the updates are from the transitions stored, and each source's counters."""
        learner = self.learner
        stored = learner.stored
        past = max(stored - learner.config.warmup, 0)
        rate = f"{learner.updates / past:.2f}" if past else "-"
        holding = self.worker.limiter is not None and self.worker.limiter.holding
        sources = "; ".join(source.counts() for source in learner.sources)
        return (
            f"{learner.updates} updates for {stored} transitions ({len(learner.replay)} in the "
            f"replay; {past} past warmup: {rate} updates per transition"
            f"{', graphs held' if holding else ''}); {sources}"
        )

    def report(self):
        """Logs the counters and appends a metrics row."""
        learner = self.learner
        self.get_logger().info(self.progress_line())
        now, updates = time.monotonic(), learner.updates
        row = {
            "updates": updates,
            "transitions": learner.stored,
            "published": sum(s.assembler.published for s in learner.sources),
            "dropped": sum(s.assembler.dropped for s in learner.sources),
            "updates_per_second": (updates - self.clock[1]) / (now - self.clock[0]),
            **learner.row_means.pop(),
        }
        self.clock = (now, updates)
        learner.write_row(self.writer, METRICS, row)

    def _check_worker(self):
        if not self.worker.done.is_set():
            return
        if self.worker.error is not None:
            error = self.worker.error
            self.get_logger().error(f"the learner stopped: {type(error).__name__}: {error}")
            raise SystemExit(1)
        self.context.try_shutdown()  # max_updates reached: ends spin

    def destroy_node(self):
        self.worker.stop()
        for source in self.live_sources:  # no message comes any more
            source.assembler.flush()
        self.get_logger().info(f"at exit: {self.progress_line()}")
        self.writer.close()
        super().destroy_node()


def main(args=None):
    torch.set_num_threads(1)  # the sim and the other nodes need the other cores
    ros_graph.run_node(
        "learner_node",
        LearnerNode,
        (BagError, ValueError),
        args,
        parameters=[
            *config_parameters(LearnerConfig()),
            *config_parameters(LearnerNodeConfig()),
            *config_parameters(NetworkConfig()),
            *config_parameters(DroQConfig()),
        ],
        summary=__doc__,
    )


if __name__ == "__main__":
    main()

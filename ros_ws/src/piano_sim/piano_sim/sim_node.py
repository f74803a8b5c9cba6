"""The sim node: steps the piano and the two hands, publishes their state and the reward.

lockstep (default): publish the state of step k (joint_states, keyboard, /clock), wait for the
goal and the command of step k, step, publish the reward of step k and the state of step k + 1.
At the end of the piece (or a termination) it publishes the final state and an END event
(naming the piece and its length, which the sim learns from the score's goals), resets and
starts the next episode. The state of a step still unanswered is published again
every `republish_period` s, for nodes that joined late; consumers drop what they already had.
realtime: steps on a wall-clock timer with the latest valid command held.

Commands of the wrong length, with NaN/inf, or for another step are rejected with a logged
error and counted; out-of-range values are clipped to the actuator range and counted. The
command last taken, sent again (a player answering a state published again), is ignored.
"""

import dataclasses
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from piano_graph import goal_message, ros_graph
from piano_graph.parameters import config_parameters
from piano_interfaces.msg import EpisodeEvent, GoalWindow, HandCommand, KeyboardState, RewardTerms
from piano_sim.errors import PianoSimError
from piano_sim.goal import Goal, goal_window
from piano_sim.physics import PianoPhysics
from piano_sim.scene import SceneConfig
from piano_sim.task import PianoTask, TaskConfig

MODES = ("lockstep", "realtime")
WAIT_LOG_PERIOD_S = 5.0  # how often the wait for subscribers says what it waits for
# The score node owns the piece's timing and the policy its observation; the sim takes only
# the task options that change what it simulates or how it scores.
SIM_TASK_FIELDS = (
    "control_timestep",
    "wrong_press_termination",
    "randomize_hand_positions",
    "accumulate_hand_offsets",
    "energy_penalty_coef",
    "ignore_fingering",
    "ot_fingering_reward",
    "disable_forearm_reward",
)


@dataclasses.dataclass(frozen=True)
class SimNodeConfig:
    """Options of the sim node; one ROS parameter each."""

    seed: int = 0
    """Seeds every episode: episode e draws from numpy's generator of [seed, e]."""
    mode: str = "lockstep"
    """lockstep | realtime."""
    max_episodes: int = 0
    """Stop stepping after this many episodes (0: run forever)."""
    wait_for_subscribers: int = 0
    """Start the first episode once this many nodes listen to the keyboard state (score,
    player, evaluator, recorder...), so that none misses the first steps; until then it says
    every few seconds what it still waits for."""
    republish_period: float = 1.0
    """Seconds before the state of an unanswered step is published again (settable live)."""

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got '{self.mode}'")
        if self.max_episodes < 0:
            raise ValueError(
                f"max_episodes must be >= 0 (0: run forever), got {self.max_episodes}"
            )
        if self.wait_for_subscribers < 0:
            raise ValueError(f"wait_for_subscribers must be >= 0, got {self.wait_for_subscribers}")
        check_republish_period(self.republish_period)


def check_republish_period(seconds):
    """Raises ValueError unless `seconds` is a valid republish_period."""
    if not seconds > 0:
        raise ValueError(f"republish_period must be > 0 s, got {seconds}")


class CommandError(ValueError):
    """A command that cannot be applied, with the reason."""


def check_command(msg, episode, step, ctrl_range):
    """The command of `msg` as an array clipped to `ctrl_range`, and how many values were clipped.

    Raises:
        CommandError: for another (episode, step), the wrong length, or non-finite values.
    """
    if (msg.episode, msg.step) != (episode, step):
        raise CommandError(
            f"stale command for episode {msg.episode} step {msg.step}; "
            f"waiting for episode {episode} step {step}"
        )
    command = np.asarray(msg.position, dtype=np.float64)
    if command.shape != (len(ctrl_range),):
        raise CommandError(
            f"command of step {msg.step} has {command.size} values, expected {len(ctrl_range)}"
        )
    if not np.isfinite(command).all():
        bad = np.flatnonzero(~np.isfinite(command)).tolist()
        raise CommandError(f"command of step {msg.step} has NaN/inf at indices {bad}")
    clipped = np.clip(command, ctrl_range[:, 0], ctrl_range[:, 1])
    return clipped, int(np.count_nonzero(clipped != command))


class SimNode(Node):
    """Serves the simulation to the graph."""

    def __init__(self):
        super().__init__("sim_node")
        self.config = ros_graph.declare_config(self, SimNodeConfig())
        scene = ros_graph.declare_config(self, SceneConfig())
        task_defaults = TaskConfig()
        task_values = {
            name: self.declare_parameter(name, getattr(task_defaults, name)).value
            for name in SIM_TASK_FIELDS
        }
        task_config = dataclasses.replace(task_defaults, **task_values)
        self.physics = PianoPhysics(scene, task_config.control_timestep)
        self.task = PianoTask(self.physics, task_config)
        self.ctrl_range = self.physics.ctrl_range
        self.dt_ns = int(round(task_config.control_timestep * 1e9))
        self.sim_time_ns = 0
        self.rejected = 0
        self.taken = None  # (episode, step, position) of the last command taken
        self.clipped = 0
        self.episode = -1
        self.step_index = 0
        self.num_steps = None
        self.piece = ""  # the piece the score's goals name, learnt with the episode's first goal
        self.goal = None
        self.command = None
        self.done = False
        self.started = False  # the first episode waits for its listeners

        out = ros_graph.STEP_HISTORY_QOS
        self.joint_pub = self.create_publisher(JointState, ros_graph.TOPIC_JOINT_STATES, out)
        self.keyboard_pub = self.create_publisher(KeyboardState, ros_graph.TOPIC_KEYBOARD, out)
        self.reward_pub = self.create_publisher(RewardTerms, ros_graph.TOPIC_REWARD, out)
        self.episode_pub = self.create_publisher(
            EpisodeEvent, ros_graph.TOPIC_EPISODE, ros_graph.EPISODE_QOS
        )
        self.clock_pub = self.create_publisher(Clock, ros_graph.TOPIC_CLOCK, 10)
        qos = ros_graph.STEP_QOS
        self.goal_sub = self.create_subscription(
            GoalWindow, ros_graph.TOPIC_GOAL, self.on_goal, qos
        )
        self.command_sub = self.create_subscription(
            HandCommand, ros_graph.TOPIC_COMMAND, self.on_command, qos
        )
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.last_publish = time.monotonic()
        if self.config.mode == "lockstep":
            self.create_timer(0.1, self.republish_if_waiting)
        else:
            self.command = self.physics.data.ctrl.tolist() + [0.0]
            self.create_timer(task_config.control_timestep, self.realtime_tick)
        self.get_logger().info(
            f"{self.config.mode} mode, seed {self.config.seed}: waiting for goals on "
            f"{self.resolve_topic_name(ros_graph.TOPIC_GOAL)} and commands on "
            f"{self.resolve_topic_name(ros_graph.TOPIC_COMMAND)}"
        )
        self.next_wait_log = time.monotonic()
        self.start_timer = self.create_timer(0.05, self.start_when_listened)

    def on_set_parameters(self, parameters):
        for parameter in parameters:
            if parameter.name == "republish_period":
                try:
                    check_republish_period(parameter.value)
                except ValueError as error:
                    return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    # Episodes.

    def start_when_listened(self):
        listeners = self.keyboard_pub.get_subscription_count()
        if listeners >= self.config.wait_for_subscribers:
            self.start_timer.cancel()
            self.started = True
            self.start_episode()
        elif time.monotonic() >= self.next_wait_log:
            self.next_wait_log = time.monotonic() + WAIT_LOG_PERIOD_S
            self.get_logger().info(self.what_the_start_waits_for(listeners))

    def what_the_start_waits_for(self, listeners):
        unheard = [p.topic_name for p in (self.joint_pub, self.keyboard_pub)
                   if p.get_subscription_count() == 0]  # fmt: skip
        unfed = [s.topic_name for s in (self.goal_sub, self.command_sub)
                 if self.count_publishers(s.topic_name) == 0]  # fmt: skip
        return (
            f"waiting for {self.config.wait_for_subscribers} subscribers of "
            f"{self.keyboard_pub.topic_name} before the first episode: {listeners} so far"
            + (f"; no subscriber yet on {', '.join(unheard)}" if unheard else "")
            + (f"; no publisher yet on {', '.join(unfed)}" if unfed else "")
        )

    def start_episode(self):
        if self.config.max_episodes and self.episode + 1 >= self.config.max_episodes:
            self.done = True
            self.get_logger().info(f"{self.config.max_episodes} episode(s) done; idle")
            return
        self.episode += 1
        self.task.reset(np.random.default_rng([self.config.seed, self.episode]))
        self.step_index = 0
        self.num_steps = None
        self.piece = ""
        self.goal = None
        if self.config.mode == "lockstep":
            self.command = None  # realtime holds the last command across episodes
        self.publish_event(EpisodeEvent.START)
        self.publish_state()

    def end_episode(self, terminated, reason):
        self.publish_state()
        self.publish_event(EpisodeEvent.END, terminated, reason)
        self.get_logger().info(
            f"episode {self.episode} ended after {self.step_index} steps"
            f"{' (' + reason + ')' if reason else ''}; {self.rejected} commands rejected, "
            f"{self.clipped} values clipped so far"
        )
        self.start_episode()

    def publish_event(self, event, terminated=False, reason=""):
        msg = EpisodeEvent(event=event, episode=self.episode, step=self.step_index)
        msg.header.stamp = self.stamp()
        msg.num_steps = self.num_steps or 0
        msg.piece = self.piece
        msg.seed = self.config.seed
        msg.terminated = terminated
        msg.reason = reason
        self.episode_pub.publish(msg)

    # State.

    def stamp(self):
        from builtin_interfaces.msg import Time

        sec, nanosec = divmod(self.sim_time_ns, 1_000_000_000)
        return Time(sec=sec, nanosec=nanosec)

    def publish_state(self):
        """The state before acting on the current step; joint_states shares its stamp."""
        stamp = self.stamp()
        self.clock_pub.publish(Clock(clock=stamp))
        joints = JointState()
        joints.header.stamp = stamp
        joints.name = list(self.physics.joint_names)
        joints.position = self.physics.joint_positions.tolist()
        joints.velocity = self.physics.joint_velocities.tolist()
        self.joint_pub.publish(joints)
        keyboard = KeyboardState(episode=self.episode, step=self.step_index)
        keyboard.header.stamp = stamp
        keyboard.key_state = self.physics.key_state.astype(np.float32).tolist()
        keyboard.key_activation = self.physics.key_activation.tolist()
        keyboard.sustain_state = float(self.physics.sustain_state)
        keyboard.sustain_activation = bool(self.physics.sustain_activation)
        self.keyboard_pub.publish(keyboard)
        self.last_publish = time.monotonic()

    def republish_if_waiting(self):
        period = self.get_parameter("republish_period").value  # settable at run time
        if self.started and not self.done and time.monotonic() - self.last_publish > period:
            self.publish_state()

    # Inputs.

    def on_goal(self, msg):
        if not self.started or self.done or msg.episode != self.episode:
            return
        if self.config.mode == "lockstep" and msg.step != self.step_index:
            return  # an answer to a state published again; the step already has its goal
        try:
            arrays = goal_message.goal_window_arrays(msg)
        except ValueError as error:
            self.get_logger().error(f"goal rejected: {error}")
            return
        window = goal_window(arrays["keys"], arrays["sustain"])
        self.goal = Goal(window, arrays["fingering"], arrays["key_fingers"])
        self.num_steps = msg.num_steps
        self.piece = msg.piece
        if self.config.mode == "lockstep":
            self.try_step()

    def on_command(self, msg):
        if not self.started or self.done:
            return
        step = self.step_index if self.config.mode == "lockstep" else msg.step
        answer = (msg.episode, msg.step, list(msg.position))
        if answer == self.taken:
            return  # answered twice: the state was published again before the first answer came
        try:
            command, clipped = check_command(msg, self.episode, step, self.ctrl_range)
        except CommandError as error:
            self.rejected += 1
            self.get_logger().error(f"command rejected ({self.rejected} so far): {error}")
            return
        if clipped:
            self.clipped += clipped
            self.get_logger().warn(
                f"step {msg.step}: {clipped} command values clipped to the actuator range "
                f"({self.clipped} so far)"
            )
        self.command = command
        self.taken = answer
        if self.config.mode == "lockstep":
            self.try_step()

    # Stepping.

    def try_step(self):
        if self.goal is None or self.command is None:
            return
        result = self.task.step(np.asarray(self.command), self.goal)
        self.sim_time_ns += self.dt_ns
        reward = RewardTerms(episode=self.episode, step=self.step_index, total=result.reward)
        reward.header.stamp = self.stamp()
        for name, value in result.reward_terms.items():
            setattr(reward, name, float(value))
        self.reward_pub.publish(reward)
        self.step_index += 1
        if self.config.mode == "lockstep":
            self.goal = self.command = None
        if result.terminated:
            self.end_episode(True, "wrong press")
        elif self.num_steps is not None and self.step_index >= self.num_steps:
            self.end_episode(False, "")
        else:
            self.publish_state()

    def realtime_tick(self):
        if self.done or not self.started:
            return
        if self.goal is None:
            self.publish_state()  # the clock the score follows, until its first goal arrives
        else:
            self.try_step()


def main(args=None):
    # a parameter given with the wrong type (republish_period:=0) is a bad parameter too
    errors = (PianoSimError, ValueError, InvalidParameterTypeException)
    parameters = [
        *config_parameters(SimNodeConfig()),
        *config_parameters(SceneConfig()),
        *config_parameters(TaskConfig(), only=SIM_TASK_FIELDS),
    ]
    ros_graph.run_node("sim_node", SimNode, errors, args, parameters, summary=__doc__)


if __name__ == "__main__":
    main()

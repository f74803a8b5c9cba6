"""The expert node: the scripted IK pianist in the graph, interchangeable with policy_node.

It prepares the piece exactly as the score node does (the same ScoreConfig parameters) and
plans it once, logging in one line the notes it skips (those without a finger); for each
KeyboardState (episode, step) it takes the JointState of the same stamp, asks the expert for
the command of that step and publishes it. Goal windows that differ from its own plan (the
score node plays another piece) are reported, once per episode.

With ``forearm_search`` the forearm commands are searched as in-process
(``piano_expert.forearm_search``, settings ``search.window`` ...): the node steps its own copy
of the scene with the commands it publishes, the state the search starts from. As long as the
measured joints are the copy's, bit for bit, it plays what the in-process search plays; where
they differ (the sim node has other scene options, or a hand offset) it says so and plays the
plan for the rest of the episode.
"""

import numpy as np
from rclpy.node import Node

from piano_expert.errors import ExpertError
from piano_expert.expert import Expert
from piano_expert.forearm_search import ForearmSearch, SearchConfig
from piano_expert.planning import describe_skipped
from piano_graph import goal_message, ros_graph
from piano_graph.joining import RecentArrivals, is_restart, stamp_ns
from piano_graph.parameters import ParameterDoc, config_parameters
from piano_graph.player_topics import create_player_endpoints
from piano_interfaces.msg import HandCommand
from piano_score.config import ScoreConfig, load_trajectory
from piano_score.music import ScoreError
from piano_sim.errors import PianoSimError
from piano_sim.physics import PianoPhysics
from piano_sim.scene import SceneConfig

REDUCED_ACTION_SPACE = ParameterDoc(
    "reduced_action_space", False, "The sim's action space (must match the sim node's)."
)
FOREARM_SEARCH = ParameterDoc(
    "forearm_search",
    False,
    "Search the forearm commands through a copy of the simulation (about 50 times slower).",
)


class ExpertNode(Node):
    """Plays the graph with the IK expert."""

    def __init__(self):
        super().__init__("expert_node")
        self.score_config = ros_graph.declare_config(self, ScoreConfig())
        reduced = self.declare_parameter(
            REDUCED_ACTION_SPACE.name, REDUCED_ACTION_SPACE.default
        ).value
        self.trajectory = load_trajectory(self.score_config)
        physics = PianoPhysics(SceneConfig(reduced_action_space=reduced))
        self.joint_names = physics.joint_names
        self.expert = Expert(self.trajectory, physics)
        search = self.declare_parameter(FOREARM_SEARCH.name, FOREARM_SEARCH.default).value
        search_config = ros_graph.declare_config(self, SearchConfig(), prefix="search.")
        # the search watches `physics`, which this node steps with its own commands
        self.search = ForearmSearch(self.expert, physics, search_config) if search else None
        self.physics = physics
        self.searching = search
        self.joints = RecentArrivals(8)  # only the latest states can still be asked for
        self.pending = {}
        self.last_answer = None
        self.warned_episodes = set()
        self.publisher = create_player_endpoints(
            self, self.on_joints, self.on_keyboard, self.on_goal
        )
        skipped = self.expert.skipped_notes
        log = self.get_logger().warning if skipped else self.get_logger().info
        log(
            f"expert planned '{self.trajectory.name}' ({len(self.trajectory)} steps): "
            + describe_skipped(skipped)
        )

    def on_joints(self, msg):
        index = {name: i for i, name in enumerate(msg.name)}
        try:
            positions = np.asarray(msg.position)[[index[name] for name in self.joint_names]]
        except KeyError as error:
            self.get_logger().error(f"joint_states lacks joint {error}")
            return
        stamp = stamp_ns(msg.header.stamp)
        self.joints.put(stamp, positions)
        keyboard = self.pending.pop(stamp, None)
        if keyboard is not None:
            self.answer(keyboard, positions)

    def on_keyboard(self, msg):
        last = self.last_answer
        if last is not None and (last.episode, last.step) == (msg.episode, msg.step):
            self.publisher.publish(last)  # the sim published the state again
            return
        if is_restart(last, msg):
            self.last_answer = None  # a new sim: its states are new, whatever their step
        if msg.step >= len(self.trajectory):
            return  # the state after the last step only closes the episode
        positions = self.joints.get(stamp_ns(msg.header.stamp))
        if positions is None:
            self.pending = {stamp_ns(msg.header.stamp): msg}
        else:
            self.answer(msg, positions)

    def on_goal(self, msg):
        if msg.episode in self.warned_episodes or msg.step >= len(self.trajectory):
            return
        goal = goal_message.goal_window_arrays(msg)
        keys, sustain = self.trajectory.window(msg.step, msg.lookahead)
        if not (np.array_equal(goal["keys"], keys) and np.array_equal(goal["sustain"], sustain)):
            self.warned_episodes.add(msg.episode)
            self.get_logger().error(
                f"episode {msg.episode}: the score node's goal of step {msg.step} ('{msg.piece}') "
                f"is not the expert's piece '{self.trajectory.name}'; set the same piece options"
            )

    def answer(self, keyboard, positions):
        command = self._search_act(keyboard, positions) if self.search else None
        if command is None:
            command = self.expert.act(keyboard.step, positions)
        msg = HandCommand(episode=keyboard.episode, step=keyboard.step, position=command.tolist())
        self.publisher.publish(msg)
        self.last_answer = msg

    def _search_act(self, keyboard, positions):
        """The search's command, or None where the copy of the scene no longer matches."""
        if keyboard.step == 0:
            self.physics.reset()
            self.searching = True
        if self.searching and not np.array_equal(self.physics.joint_positions, positions):
            self.searching = False
            self.get_logger().warning(
                f"episode {keyboard.episode}: at step {keyboard.step} the sim's joints are not "
                "the expert's copy of the scene (other scene options or a hand offset?); "
                "playing the plan without the forearm search until the episode ends"
            )
            self.search.restart()  # back to the plan
        if not self.searching:
            return None
        command = self.search.act(keyboard.step, positions)
        self.physics.step(command)
        return command


def main(args=None):
    ros_graph.run_node(
        "expert_node",
        ExpertNode,
        (ScoreError, ExpertError, PianoSimError, ValueError),
        args,
        parameters=[
            *config_parameters(ScoreConfig()),
            REDUCED_ACTION_SPACE,
            FOREARM_SEARCH,
            *config_parameters(SearchConfig(), prefix="search."),
        ],
        summary=__doc__,
    )


if __name__ == "__main__":
    main()

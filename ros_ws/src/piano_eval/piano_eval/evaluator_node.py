"""The evaluator node: live key and pedal P/R/F1 of every episode of the graph.

Publishes a Metrics message per scored step (that frame and the running means; the pedal's
are NaN while no goal asked for it) and, when the sim announces an episode's end, logs a
one-line summary and, if `report_path` is set, writes the report JSON there (no file
otherwise). An episode it cannot score is named in one line with the reason: its start was
missed, a new sim replaced the one that played it, or its END came without all its steps
(logged once nothing more of it came for `GIVE_UP_S` s).
"""

import math
import time

from rclpy.node import Node

from piano_eval.evaluation import RunEvaluation, write_report
from piano_graph import goal_message, ros_graph
from piano_graph.parameters import ParameterDoc
from piano_interfaces.msg import EpisodeEvent, GoalWindow, KeyboardState, Metrics

GIVE_UP_S = 2.0


REPORT_PATH = ParameterDoc(
    "report_path", "", "Where the report JSON is written at the end of each episode (empty: none)."
)


class EvaluatorNode(Node):
    """Joins keyboard and goal streams on (episode, step) and scores them."""

    def __init__(self):
        super().__init__("evaluator_node")
        self.report_path = self.declare_parameter(REPORT_PATH.name, REPORT_PATH.default).value
        self.run = RunEvaluation(
            on_step=self.publish_step, on_complete=self.write_report, on_skip=self.report_skip
        )
        self.ended = {}  # episode -> when its END or a later message of it came (monotonic s)
        self.publisher = self.create_publisher(
            Metrics, ros_graph.TOPIC_METRICS, ros_graph.STEP_HISTORY_QOS
        )
        self.create_subscription(
            KeyboardState, ros_graph.TOPIC_KEYBOARD, self.on_keyboard, ros_graph.STEP_QOS
        )
        self.create_subscription(
            GoalWindow, ros_graph.TOPIC_GOAL, self.on_goal, ros_graph.STEP_QOS
        )
        self.create_subscription(
            EpisodeEvent, ros_graph.TOPIC_EPISODE, self.on_episode, ros_graph.EPISODE_QOS
        )
        self.create_timer(GIVE_UP_S / 4, self.give_up_on_stalled)
        where = f"report at {self.report_path}" if self.report_path else "no report file"
        self.get_logger().info(f"evaluating every episode; {where}")

    def on_goal(self, msg):
        self.heard(msg.episode)
        goal = goal_message.goal_window_arrays(msg)
        self.run.add_goal(msg.episode, msg.step, goal["keys"][0], goal["sustain"][0], msg.piece)

    def on_keyboard(self, msg):
        self.heard(msg.episode)
        self.run.add_keyboard(msg.episode, msg.step, msg.key_activation, msg.sustain_activation)

    def on_episode(self, msg):
        if msg.event == EpisodeEvent.END:
            self.ended[msg.episode] = time.monotonic()
            self.run.end(msg.episode, msg.step, msg.terminated, msg.seed)

    def heard(self, episode):
        if episode in self.ended:
            self.ended[episode] = time.monotonic()  # its last states may still be coming

    def give_up_on_stalled(self):
        now = time.monotonic()
        for episode, last in list(self.ended.items()):
            if now - last > GIVE_UP_S:
                del self.ended[episode]
                self.run.give_up(episode)

    def publish_step(self, evaluation, step, key_score, sustain_score):
        pedal = evaluation.sustain.applicable
        out = Metrics(episode=evaluation.episode, step=step, frames=evaluation.steps)
        out.step_key_f1 = key_score.f1
        out.step_sustain_f1 = sustain_score.f1
        out.key_precision = evaluation.keys.precision
        out.key_recall = evaluation.keys.recall
        out.key_f1 = evaluation.keys.f1
        out.sustain_precision = evaluation.sustain.precision if pedal else math.nan
        out.sustain_recall = evaluation.sustain.recall if pedal else math.nan
        out.sustain_f1 = evaluation.sustain.f1 if pedal else math.nan
        out.wrong_notes = evaluation.keys.wrong_notes
        out.missed_notes = evaluation.keys.missed_notes
        self.publisher.publish(out)

    def write_report(self, evaluation, report):
        summary = evaluation.summary_line()
        if self.report_path:
            write_report(self.report_path, report)
            summary += f"; report {self.report_path}"
        self.get_logger().info(summary)

    def report_skip(self, episode, reason):
        self.get_logger().warning(f"episode {episode} not scored: {reason}")


def main(args=None):
    ros_graph.run_node(
        "evaluator_node", EvaluatorNode, args=args, parameters=[REPORT_PATH], summary=__doc__
    )


if __name__ == "__main__":
    main()

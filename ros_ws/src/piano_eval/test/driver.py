"""Test policy run in its own process: answers every KeyboardState with a HandCommand.

Each (episode, step) is answered once (the sim publishes an unanswered state again). The right
wrist and first two fingers press down for steps 10-19, 30-39, ... (which plays two keys) and
the sustain pedal is down for steps 20-29; everything else is 0. It prints ``answered E S`` for
every state it answers, so a test can check that the run went through every step. With
``--wait-for-subscribers N`` it answers only once N subscribers (e.g. the sim, a recorder and
the test) have matched its command publisher, so none of them misses the first commands.
"""

import argparse
import time

import rclpy

from piano_graph import ros_graph
from piano_interfaces.msg import HandCommand, KeyboardState

NUM_ACTUATORS = 45
# Actuator indices (piano_sim's order): wrist flexion, first and middle finger knuckles, pedal.
RH_WRIST, RH_FIRST_KNUCKLE, RH_MIDDLE_KNUCKLE, SUSTAIN = 1, 8, 11, 44
PRESS = {RH_WRIST: 0.48, RH_FIRST_KNUCKLE: 0.8, RH_MIDDLE_KNUCKLE: 0.8}


def command(step: int) -> list[float]:
    """The 45 actuator values for `step`."""
    position = [0.0] * NUM_ACTUATORS
    if (step // 10) % 2 == 1:
        for index, value in PRESS.items():
            position[index] = value
    if 20 <= step < 30:
        position[SUSTAIN] = 1.0
    return position


def make_driver(wait_for_subscribers: int):
    """The driver node, once ``wait_for_subscribers`` have matched its command publisher.

    Raises:
        TimeoutError: they did not within 30 s.
    """
    node = rclpy.create_node("driver")
    publisher = node.create_publisher(
        HandCommand, ros_graph.TOPIC_COMMAND, ros_graph.STEP_HISTORY_QOS
    )
    deadline = time.monotonic() + 30
    while publisher.get_subscription_count() < wait_for_subscribers:
        if time.monotonic() > deadline:
            node.destroy_node()
            raise TimeoutError("too few subscribers")
        time.sleep(0.01)
    answered = set()

    def on_keyboard(msg):
        if (msg.episode, msg.step) in answered:
            return
        answered.add((msg.episode, msg.step))
        publisher.publish(
            HandCommand(episode=msg.episode, step=msg.step, position=command(msg.step))
        )
        print(f"answered {msg.episode} {msg.step}", flush=True)

    node.create_subscription(
        KeyboardState, ros_graph.TOPIC_KEYBOARD, on_keyboard, ros_graph.STEP_QOS
    )
    return node


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--wait-for-subscribers", type=int, default=1)
    args = parser.parse_args()
    ros_graph.run_node(
        "driver", lambda: make_driver(args.wait_for_subscribers), startup_errors=(TimeoutError,)
    )


if __name__ == "__main__":
    main()

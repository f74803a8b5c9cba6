"""The GoalWindow message and the trajectory it carries, both ways (no rclpy: bags use it too)."""

import numpy as np

from piano_score.trajectory import NUM_FINGERS, NUM_KEYS, NoteTrajectory


def goal_window_message(trajectory: NoteTrajectory, episode: int, step: int, lookahead: int):
    """The GoalWindow of `step`: frames step..step+lookahead and the fingering of frame `step`.

    The state after the last step (step T) gets frame T-1's window and fingering, as the env's
    (and RoboPianist's) last observation keeps them.
    """
    from piano_interfaces.msg import GoalWindow

    frame = min(step, len(trajectory) - 1)
    keys, sustain = trajectory.window(frame, lookahead)
    msg = GoalWindow()
    msg.episode = episode
    msg.step = step
    msg.num_steps = len(trajectory)
    msg.lookahead = lookahead
    msg.keys = keys.ravel().tolist()
    msg.sustain = sustain.tolist()
    if trajectory.key_fingers is not None:
        fingers = trajectory.key_fingers[frame]
        msg.key_fingers = fingers.astype(np.int8).tolist()
        fingering = np.zeros(NUM_FINGERS, dtype=bool)
        fingering[fingers[fingers >= 0]] = True
        msg.fingering = fingering.tolist()
    msg.piece = trajectory.name
    return msg


def goal_window_arrays(msg) -> dict:
    """A GoalWindow as arrays: keys (L+1, 88), sustain (L+1,), fingering (10,), key_fingers."""
    frames = msg.lookahead + 1
    keys = np.asarray(msg.keys, dtype=bool)
    if keys.size != frames * NUM_KEYS or len(msg.sustain) != frames:
        raise ValueError(
            f"GoalWindow of step {msg.step}: {keys.size} keys and {len(msg.sustain)} sustain "
            f"values do not fit lookahead {msg.lookahead}"
        )
    key_fingers = None
    if len(msg.key_fingers):
        key_fingers = np.asarray(msg.key_fingers, dtype=np.int8)
        if key_fingers.shape != (NUM_KEYS,):
            raise ValueError(f"GoalWindow of step {msg.step}: key_fingers must hold {NUM_KEYS}")
    return {
        "keys": keys.reshape(frames, NUM_KEYS),
        "sustain": np.asarray(msg.sustain, dtype=bool),
        "fingering": np.asarray(msg.fingering, dtype=bool),
        "key_fingers": key_fingers,
    }

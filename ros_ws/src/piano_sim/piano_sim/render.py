"""Offscreen pictures of the scene: a PNG of one state, a GIF or MP4 of a sequence of states.

MuJoCo chooses its OpenGL backend from MUJOCO_GL when it is first imported. Headless machines
need ``MUJOCO_GL=egl`` (Debian: libegl1 and the Mesa drivers libegl-mesa0, libgl1-mesa-dri) or
``MUJOCO_GL=osmesa`` (libosmesa6); ``main`` sets egl when the variable is unset. Pressed keys
are drawn green, as RoboPianist does. MP4 needs the optional ``imageio`` and ``imageio-ffmpeg``
packages; GIF needs only Pillow.

A sequence of states is an ``.npz`` file with ``joint_positions`` (T, 52) in
``PianoPhysics.joint_names`` order and ``key_state`` (T, 88) normalised key angles: what the
sim node publishes on joint_states and keyboard.
"""

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from piano_graph import topics
from piano_sim.errors import ConfigError, PianoSimError

PRESSED_KEY_RGBA = (0.2, 0.8, 0.2, 1.0)
DEFAULT_CAMERA = "back"
DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 20


class SceneRenderer:
    """Renders a PianoPhysics offscreen, pressed keys in green."""

    def __init__(self, physics, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1]):
        """Creates the OpenGL context (needs a working MUJOCO_GL backend)."""
        import mujoco

        self.physics = physics
        self._renderer = mujoco.Renderer(physics.model, height=height, width=width)
        self._key_geoms = physics.key_geom_ids
        self._key_rgba = physics.model.geom_rgba[self._key_geoms].copy()

    def render(self, camera: str = DEFAULT_CAMERA) -> np.ndarray:
        """(height, width, 3) uint8 image of the current state from ``camera``."""
        model = self.physics.model
        model.geom_rgba[self._key_geoms] = np.where(
            self.physics.key_activation[:, None], PRESSED_KEY_RGBA, self._key_rgba
        )
        try:
            self._renderer.update_scene(self.physics.data, camera=camera)
            return self._renderer.render().copy()
        finally:
            model.geom_rgba[self._key_geoms] = self._key_rgba

    def close(self) -> None:
        """Frees the OpenGL context."""
        self._renderer.close()


def load_states(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(joint_positions (T, J), key_state (T, 88)) from an ``.npz`` file."""
    with np.load(path) as states:
        missing = {"joint_positions", "key_state"} - set(states.files)
        if missing:
            raise ConfigError(f"{path} lacks the array(s) {', '.join(sorted(missing))}")
        joints, keys = states["joint_positions"], states["key_state"]
    if len(joints) != len(keys) or keys.ndim != 2 or keys.shape[1] != 88:
        raise ConfigError(f"{path}: joint_positions {joints.shape} and key_state {keys.shape} "
                          "must have the same length, key_state 88 columns")  # fmt: skip
    return joints, keys


def states_from_bag(bag: Path, joint_names, namespace: str = topics.DEFAULT_NAMESPACE):
    """(joint_positions (T, J), key_state (T, 88)) of a recorded performance, one per step.

    The sim's JointState and KeyboardState of a step share a stamp; a state it published again
    while waiting is taken once.
    """
    from piano_eval.bag import BagError, DecodedMessages

    keyboard = topics.full_name(topics.KEYBOARD, namespace)
    streams = {
        topics.full_name(topics.JOINT_STATES, namespace): topics.TYPES[topics.JOINT_STATES],
        keyboard: topics.TYPES[topics.KEYBOARD],
    }
    joints, keys = {}, {}
    try:
        for topic, msg in DecodedMessages(bag, streams):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if topic == keyboard:
                keys.setdefault(stamp, np.asarray(msg.key_state, dtype=np.float64))
            else:
                index = {name: i for i, name in enumerate(msg.name)}
                missing = [name for name in joint_names if name not in index]
                if missing:
                    raise ConfigError(f"{bag}: joint_states lacks {missing[:3]}")
                positions = np.asarray(msg.position)[[index[name] for name in joint_names]]
                joints.setdefault(stamp, positions)
    except BagError as error:
        raise ConfigError(str(error)) from None
    stamps = sorted(joints.keys() & keys.keys())
    if not stamps:
        raise ConfigError(f"{bag}: no step with both joint_states and keyboard to film")
    return np.stack([joints[t] for t in stamps]), np.stack([keys[t] for t in stamps])


def video_writer(path: Path, fps: int):
    """A function that writes a list of frames to ``path``: GIF (Pillow) or MP4 (imageio).

    Raises:
        ConfigError: an unknown format, or MP4 without imageio and imageio-ffmpeg.
    """
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        def write_gif(frames):
            images = [Image.fromarray(frame) for frame in frames]
            images[0].save(
                path, save_all=True, append_images=images[1:], duration=1000 / fps, loop=0
            )

        return write_gif
    if suffix == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError as error:
            raise ConfigError(
                "writing MP4 needs the imageio and imageio-ffmpeg packages; write a .gif instead"
            ) from error
        return lambda frames: imageio.mimwrite(path, frames, fps=fps, macro_block_size=1)
    raise ConfigError(f"unknown video format {path.suffix!r}: use .gif or .mp4")


def main(argv: list[str] | None = None) -> None:
    """CLI: a PNG of the initial scene, or a GIF/MP4 of states (an .npz file or a bag)."""
    parser = argparse.ArgumentParser(prog="render", description=main.__doc__)
    parser.add_argument("--output", type=Path, required=True, help=".png, .gif or .mp4")
    states = parser.add_mutually_exclusive_group()
    states.add_argument("--states", type=Path, default=None, help=".npz sequence to animate")
    states.add_argument("--bag", type=Path, default=None, help="a recorded performance to film")
    parser.add_argument("--camera", default=DEFAULT_CAMERA, help="back or top")
    parser.add_argument("--width", type=int, default=DEFAULT_SIZE[0])
    parser.add_argument("--height", type=int, default=DEFAULT_SIZE[1])
    parser.add_argument("--fps", type=int, default=DEFAULT_FPS)
    parser.add_argument("--reduced-action-space", action="store_true")
    args = parser.parse_args(argv)
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")
    from PIL import Image

    from piano_sim.physics import PianoPhysics
    from piano_sim.scene import SceneConfig

    try:
        animate = args.states is not None or args.bag is not None
        if not animate and args.output.suffix.lower() != ".png":
            raise ConfigError("a single picture is written as .png")
        write = video_writer(args.output, args.fps) if animate else None
        physics = PianoPhysics(SceneConfig(reduced_action_space=args.reduced_action_space))
        if args.bag is not None:
            sequence = states_from_bag(args.bag, physics.joint_names)
        elif args.states is not None:
            sequence = load_states(args.states)
        renderer = SceneRenderer(physics, args.width, args.height)
        if write is None:
            Image.fromarray(renderer.render(args.camera)).save(args.output)
        else:
            frames = []
            for joints, keys in zip(*sequence):
                physics.set_state(joints, keys)
                frames.append(renderer.render(args.camera))
            write(frames)
        renderer.close()
    except PianoSimError as error:
        parser.exit(1, f"error: {error}\n")
    print(args.output)


if __name__ == "__main__":
    main()

"""PianoEnv, the Gymnasium environment, and make_env, the factory everyone uses.

Actions are canonical, in [-1, 1] (mapped linearly onto the actuator ranges, sustain last).
An episode lasts the length of the piece; its end is a truncation (RoboPianist bootstraps
through it), a wrong press with ``wrong_press_termination`` a termination.
"""

import gymnasium
import numpy as np
from gymnasium import spaces

from piano_score.trajectory import NoteTrajectory
from piano_sim.actions import canonical_to_actuator
from piano_sim.errors import ConfigError
from piano_sim.observation import flatten_observation, observation_space
from piano_sim.physics import PianoPhysics
from piano_sim.scene import SceneConfig, config_from_options
from piano_sim.task import PianoTask, TaskConfig


class PianoEnv(gymnasium.Env):
    """Two Shadow Hands playing a piece on the piano (Dict observations, canonical actions)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        trajectory: NoteTrajectory,
        scene_config: SceneConfig | None = None,
        task_config: TaskConfig | None = None,
        seed: int | None = None,
    ):
        """Builds the simulation for ``trajectory``.

        Args:
            trajectory: the piece.
            scene_config: model options; defaults if None.
            task_config: task options; defaults if None.
            seed: seeds the generator of the first reset that gets no seed.
        """
        task_config = task_config or TaskConfig()
        self.physics = PianoPhysics(scene_config, task_config.control_timestep)
        self.task = PianoTask(self.physics, task_config, trajectory)
        ctrl_range = self.physics.ctrl_range
        self.observation_space = observation_space(
            task_config.n_steps_lookahead,
            self.physics.joints_per_hand,
            ctrl_range if task_config.action_reward_observation else None,
            fingering=self.task.observes_fingering,
        )
        self.action_space = spaces.Box(-1.0, 1.0, (len(ctrl_range),), np.float32, seed=seed)
        if seed is not None:
            self._np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(seed)
        self._goal = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Starts the piece from its first frame; returns (observation, info)."""
        super().reset(seed=seed)
        self.task.reset(self.np_random)
        self._goal = self.task.goal()
        info = self._info(dict.fromkeys(self.task.reward_term_names, 0.0))
        return self.task.observation(self._goal), info

    def step(self, action: np.ndarray):
        """One control step with a canonical action; Gymnasium's 5-tuple."""
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ConfigError(
                f"action must have shape {self.action_space.shape}, got {action.shape}"
            )
        return self.step_command(canonical_to_actuator(action, self.physics.ctrl_range))

    def step_command(self, command: np.ndarray):
        """``step`` with the command in actuator units, applied as given (as the graph's
        simulator applies a HandCommand, and RoboPianist its action); the canonical action's
        round trip would move it in its last bits."""
        if self._goal is None:
            raise ConfigError("call reset() before step()")
        scored = self._goal
        result = self.task.step(command, scored)
        self._goal = self.task.goal()
        info = self._info(result.reward_terms)
        info["goal_keys"] = scored.keys
        info["goal_sustain"] = scored.sustain
        info["wrong_press"] = result.wrong_press
        truncated = result.song_over and not result.terminated
        observation = self.task.observation(self._goal)
        return observation, result.reward, result.terminated, truncated, info

    def _info(self, reward_terms: dict[str, float]) -> dict:
        return {
            "key_activation": self.physics.key_activation.copy(),
            "sustain_activation": self.physics.sustain_activation,
            "reward_terms": reward_terms,
            "step": self.task.step_index,
        }

    def flatten(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """The flat vector of ``observation`` (RoboPianist's sorted-key order)."""
        return flatten_observation(observation)

    @property
    def num_steps(self) -> int:
        """Episode length in control steps."""
        return self.task.num_steps


def load_trajectory(
    piece_or_trajectory: str | NoteTrajectory, control_timestep: float
) -> NoteTrajectory:
    """A trajectory as given, or the one of a named piece from ``piano_score.music``."""
    if isinstance(piece_or_trajectory, NoteTrajectory):
        return piece_or_trajectory
    if not isinstance(piece_or_trajectory, str):
        raise ConfigError(
            f"expected a piece name or a NoteTrajectory, got {type(piece_or_trajectory).__name__}"
        )
    from piano_score.music import load_score

    return load_score(piece_or_trajectory).trajectory(control_timestep=control_timestep)


def make_env(
    piece_or_trajectory: str | NoteTrajectory, seed: int | None = None, **options
) -> PianoEnv:
    """Builds a PianoEnv.

    Args:
        piece_or_trajectory: a piece name known to ``piano_score.music.load_score`` (e.g.
            "twinkle") or a NoteTrajectory.
        seed: seeds the first reset that gets no seed.
        **options: fields of SceneConfig and TaskConfig, e.g. ``n_steps_lookahead=10``,
            ``reduced_action_space=True``, ``wrong_press_termination=True``.

    Raises:
        ConfigError: an unknown option, or options that do not fit together.
        AssetsMissingError: the Shadow Hand assets are not available.
    """
    scene_config, rest = config_from_options(SceneConfig, options)
    task_config, unknown = config_from_options(TaskConfig, rest)
    if unknown:
        raise ConfigError(f"unknown option(s) {', '.join(sorted(unknown))} for make_env")
    trajectory = load_trajectory(piece_or_trajectory, task_config.control_timestep)
    return PianoEnv(trajectory, scene_config, task_config, seed=seed)

"""PianoTask: RoboPianist's piano task (rewards, observations, termination) over PianoPhysics.

The task scores step t against the goal the agent saw before acting (frame 0 of goal t), as
RoboPianist does. Goals come from the task's own trajectory, or from outside (the score node)
when ``step`` is given one.

By default the task is RoboPianist 1.0.10's: a piece without fingering (or with
``ignore_fingering``) has no fingering observation and four reward terms (key press, sustain,
energy, forearm); ``ot_fingering_reward`` adds RP1M's optimal-transport fingering term for
them. docs/fidelity.md lists every option that departs from RoboPianist 1.0.10.
"""

import math
from dataclasses import dataclass

import numpy as np

from piano_score.trajectory import NoteTrajectory
from piano_sim import rewards
from piano_sim.errors import ConfigError
from piano_sim.goal import Goal, GoalSequence, prepend_silence
from piano_sim.observation import build_observation
from piano_sim.physics import PianoPhysics

HAND_OFFSET_RANGE = 0.05  # m, half-width of randomize_hand_positions' uniform offset
# Every term a step may have, in RoboPianist's order; a step has those its options enable.
REWARD_TERMS = ("key_press", "sustain", "energy", "fingering", "forearm")


@dataclass(frozen=True)
class TaskConfig:
    """Options of the task (RoboPianist's names and meanings)."""

    n_steps_lookahead: int = 10
    """L: the goal holds the current frame and the next L frames."""
    control_timestep: float = 0.05
    """Seconds per control step (one frame of the note trajectory)."""
    wrong_press_termination: bool = False
    """End the episode (terminated, no bootstrap) when a key outside the goal is pressed."""
    initial_buffer_time: float = 0.0
    """Seconds of silence prepended to the piece."""
    randomize_hand_positions: bool = False
    """Shift both hands along the keyboard by one uniform offset in [-0.05, 0.05] m per episode,
    drawn afresh from the rest places at each reset (the env's generator)."""
    accumulate_hand_offsets: bool = False
    """With randomize_hand_positions, RoboPianist 1.0.10's semantics: each reset adds its new
    offset to the previous ones (its shift_pose acts on a model kept across resets), so the
    hands drift as a random walk (about 0.3 m after 40 resets)."""
    energy_penalty_coef: float = rewards.ENERGY_PENALTY_COEF
    """Weight of the actuator power penalty."""
    ignore_fingering: bool = False
    """Treat the piece as unfingered (RoboPianist's disable_fingering_reward): no fingering
    observation, no fingering term."""
    ot_fingering_reward: bool = False
    """Not in RoboPianist 1.0.10: for a piece without fingering (or with ignore_fingering),
    score the fingering by RP1M's optimal-transport term (Hungarian matching of fingertips to
    goal keys; 1 when no key is due) and keep a zero fingering observation (1130 values)."""
    disable_forearm_reward: bool = False
    """Drop the forearm-collision term."""
    action_reward_observation: bool = False
    """Add the previous command and reward to the observation."""

    def __post_init__(self):
        if self.n_steps_lookahead < 0:
            raise ConfigError(f"n_steps_lookahead must be >= 0, got {self.n_steps_lookahead}")
        if self.control_timestep <= 0:
            raise ConfigError(f"control_timestep must be > 0, got {self.control_timestep}")
        if self.initial_buffer_time < 0:
            raise ConfigError(f"initial_buffer_time must be >= 0, got {self.initial_buffer_time}")


@dataclass(frozen=True)
class StepResult:
    """Outcome of one control step.

    Attributes:
        reward: the sum of the terms.
        reward_terms: each term by name (``REWARD_TERMS``).
        wrong_press: a key outside the goal was down after the step.
        terminated: the episode ends without bootstrapping (wrong press with
            ``wrong_press_termination``).
        song_over: the last frame of the task's trajectory has been played (RoboPianist then
            still bootstraps: a truncation).
    """

    reward: float
    reward_terms: dict[str, float]
    wrong_press: bool
    terminated: bool
    song_over: bool


class PianoTask:
    """Steps a PianoPhysics and scores it against goals."""

    def __init__(
        self,
        physics: PianoPhysics,
        config: TaskConfig | None = None,
        trajectory: NoteTrajectory | None = None,
    ):
        """Sets up the task.

        Args:
            physics: the simulation; its control timestep must equal the config's.
            config: task options; defaults if None.
            trajectory: the piece; None when goals always come from outside.
        """
        self.physics = physics
        self.config = config or TaskConfig()
        if not math.isclose(physics.control_timestep, self.config.control_timestep):
            raise ConfigError(
                f"physics control timestep {physics.control_timestep} differs from the task's "
                f"{self.config.control_timestep}"
            )
        self.goals = None
        self.trajectory = None
        """the piece as the episode plays it (its initial silence prepended); None without one"""
        if trajectory is not None:
            if not math.isclose(trajectory.control_timestep, self.config.control_timestep):
                raise ConfigError(
                    f"trajectory control_timestep {trajectory.control_timestep} differs from "
                    f"the task's {self.config.control_timestep}"
                )
            buffer_frames = round(self.config.initial_buffer_time / self.config.control_timestep)
            self.trajectory = prepend_silence(trajectory, buffer_frames)
            self.goals = GoalSequence(
                self.trajectory,
                self.config.n_steps_lookahead,
                use_fingering=not self.config.ignore_fingering,
            )
        self.step_index = 0
        self.last_command = np.zeros(len(physics.actuator_names))
        self.last_reward = 0.0

    @property
    def num_steps(self) -> int | None:
        """Episode length in control steps (the trajectory's length); None without one."""
        return None if self.goals is None else len(self.goals)

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Starts an episode; ``rng`` draws the hand offset when randomize_hand_positions."""
        offset = 0.0
        if self.config.randomize_hand_positions:
            if rng is None:
                raise ConfigError("randomize_hand_positions needs a random generator")
            offset = float(rng.uniform(-HAND_OFFSET_RANGE, HAND_OFFSET_RANGE))
        accumulate = self.config.randomize_hand_positions and self.config.accumulate_hand_offsets
        self.physics.reset(hand_offset=offset, accumulate=accumulate)
        self.step_index = 0
        self.last_command = np.zeros(len(self.physics.actuator_names))
        self.last_reward = 0.0

    @property
    def observes_fingering(self) -> bool:
        """Whether the observation has the fingering part (the piece's fingering is used, or
        ot_fingering_reward); True for a task without a trajectory."""
        if self.goals is None or self.config.ot_fingering_reward:
            return True
        return self.goals.has_fingering

    @property
    def reward_term_names(self) -> tuple[str, ...]:
        """The terms of this task's steps (fingering: as ``observes_fingering``)."""
        names = ("key_press", "sustain", "energy")
        if self.observes_fingering:
            names += ("fingering",)
        if not self.config.disable_forearm_reward:
            names += ("forearm",)
        return names

    def goal(self) -> Goal:
        """The goal of the current step, from the task's trajectory."""
        if self.goals is None:
            raise ConfigError("this task has no trajectory: pass the goal to step()")
        return self.goals.goal(self.step_index)

    def observation(self, goal: Goal) -> dict[str, np.ndarray]:
        """The observation of the current state with ``goal``."""
        rh_joints, lh_joints = self.physics.hand_joint_positions()
        with_action = self.config.action_reward_observation
        observes_fingering = goal.key_fingers is not None or self.config.ot_fingering_reward
        if self.goals is not None:
            observes_fingering = self.observes_fingering
        return build_observation(
            goal.window,
            goal.fingering if observes_fingering else None,
            self.physics.key_state,
            self.physics.sustain_state,
            rh_joints,
            lh_joints,
            previous_action=self.last_command if with_action else None,
            previous_reward=self.last_reward if with_action else None,
        )

    def step(self, command: np.ndarray, goal: Goal | None = None) -> StepResult:
        """Applies ``command`` for one control step and scores the result.

        Args:
            command: (A,) actuator units in ``physics.actuator_names`` order, applied as
                given: MuJoCo clamps the hand controls to their ranges, the sustain value is
                not clipped (as RoboPianist).
            goal: the goal the agent acted on; the task's own for this step if None.
        """
        goal = goal if goal is not None else self.goal()
        command = np.array(command, dtype=np.float64)
        shape = (len(self.physics.actuator_names),)
        if command.shape != shape:
            raise ConfigError(f"command must have shape {shape}, got {command.shape}")
        self.physics.step(command)
        goal_keys = goal.keys
        terms = self.reward_terms(goal)
        reward = sum(terms.values())
        wrong_press = bool((self.physics.key_activation & ~goal_keys).any())
        self.step_index += 1
        self.last_command = command
        self.last_reward = reward
        return StepResult(
            reward=reward,
            reward_terms=terms,
            wrong_press=wrong_press,
            terminated=self.config.wrong_press_termination and wrong_press,
            song_over=self.goals is not None and self.step_index >= len(self.goals),
        )

    def reward_terms(self, goal: Goal) -> dict[str, float]:
        """Each reward term of the current state against ``goal``'s first frame, in
        RoboPianist's order (the total is their sum in this order).

        The fingering term is there when the goal has the piece's fingering, or as the
        optimal-transport term with ot_fingering_reward; the forearm term unless disabled.
        """
        physics = self.physics
        goal_keys = goal.keys
        terms = {
            "key_press": rewards.key_press_reward(
                goal_keys, physics.key_state, physics.key_activation
            ),
            "sustain": rewards.sustain_reward(goal.sustain, physics.sustain_activation),
            "energy": rewards.energy_reward(
                physics.actuator_force, physics.actuator_velocity, self.config.energy_penalty_coef
            ),
        }
        if goal.key_fingers is not None:
            # RoboPianist's order: the right hand's keys, then the left hand's, each by key.
            keys = np.flatnonzero(goal.key_fingers >= 0)
            keys = np.concatenate(
                [keys[goal.key_fingers[keys] < 5], keys[goal.key_fingers[keys] >= 5]]
            )
            fingertips = physics.fingertip_positions[goal.key_fingers[keys]]
            terms["fingering"] = rewards.fingering_reward(
                fingertips, physics.key_target_positions(keys)
            )
        elif self.config.ot_fingering_reward:
            targets = physics.key_target_positions(np.flatnonzero(goal_keys))
            terms["fingering"] = rewards.ot_fingering_reward(physics.fingertip_positions, targets)
        if not self.config.disable_forearm_reward:
            terms["forearm"] = rewards.forearm_reward(physics.forearms_touch())
        return terms

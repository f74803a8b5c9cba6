"""The scripted expert pianist: a fingering-driven plan of fingertip targets, solved by IK.

``Expert`` composes the plan of the piece, made once (``piano_expert.planning``), with the
IK acting of each step (``piano_expert.acting``); its settings are an ``ExpertConfig``
(``piano_expert.config``). Episodes are played by ``piano_eval.episodes.play_episode``.
"""

import numpy as np

from piano_expert.acting import IKActor
from piano_expert.config import ExpertConfig
from piano_expert.errors import ExpertError
from piano_expert.forearm import ForearmDynamics
from piano_expert.planning import finger_presses, plan_piece, shift_forearms
from piano_score.trajectory import NoteTrajectory
from piano_sim.hands import HAND_SIDES


class Expert:
    """Plays a fingered trajectory with the two Shadow Hands by planned fingertips and IK.

    ``act`` needs only what travels on the graph's topics besides the trajectory: the step
    index and the measured joint positions. It is deterministic.

    Attributes:
        config: the expert's settings.
        trajectory: the piece.
        plan: the whole piece's targets and forearm commands.
        presses: each finger's presses (``planning.finger_presses``).
        skipped_notes: the notes not played (``planning.SkippedNote``), in time order.
        actor: the IK acting (``acting.IKActor``).
    """

    def __init__(self, trajectory: NoteTrajectory, physics, config: ExpertConfig | None = None):
        """Plans the piece (about 0.1 s per second of music).

        Args:
            trajectory: the piece as the episode plays it (with any initial silence of the
                task prepended), with fingering: e.g. ``Score.trajectory()``, whose
                "annotated" fingering plans what the score lacks. Notes without a finger are
                skipped (``skipped_notes``).
            physics: a ``piano_sim.physics.PianoPhysics`` of the scene that will be played;
                its ``model``, ``joint_names``, ``actuator_names``, ``ctrl_range`` and
                ``n_substeps`` are read, nothing is stepped or changed. The forearm plan
                assumes the hands where the model has them now (no random hand offset yet).
            config: the expert's settings; defaults if None.

        Raises:
            ExpertError: the trajectory has no fingering at all.
        """
        self.config = config or ExpertConfig()
        self.trajectory = trajectory
        self.actor = IKActor(physics, self.config)
        self.presses, self.skipped_notes = finger_presses(trajectory, self.config)
        self._forearm_dynamics = [
            ForearmDynamics.of(physics.model, side, physics.n_substeps) for side in HAND_SIDES
        ]
        self._first_plan = plan_piece(
            self.presses,
            len(trajectory) + 1,
            self.config,
            self.actor.reach,
            self.actor.resting_y,
            self._forearm_dynamics,
            [self.actor.forearm_limits(hand) for hand in range(len(HAND_SIDES))],
        )
        self.plan = self._first_plan

    @property
    def hands(self):
        """The two hands' IK (right, left)."""
        return self.actor.hands

    def __len__(self) -> int:
        """Steps of the piece."""
        return len(self.trajectory)

    def shift_forearms(self, offsets: np.ndarray) -> None:
        """Adds ``offsets`` (T + 1, 2), in m, to the two hands' forearm_tx commands of the plan
        as first made, and predicts the forearms under them; the fingertip targets stay.

        Raises:
            ExpertError: the offsets are not one (right, left) pair per step of the plan.
        """
        self.plan = shift_forearms(self._first_plan, offsets, self._forearm_dynamics)

    def act(self, step: int, joint_positions: np.ndarray) -> np.ndarray:
        """The command of control step ``step``, from the measured joint positions.

        Args:
            step: the control step (frame of the trajectory) about to be played; past the end
                of the piece the hands lift and wait.
            joint_positions: (J,) the hands' joint positions in ``actor.joint_names`` order.

        Returns:
            (A,) position targets in actuator units, ``actor.actuator_names`` order (sustain
            last).

        Raises:
            ExpertError: a negative step or joint positions of the wrong size.
        """
        if step < 0:
            raise ExpertError(f"step must be >= 0, got {step}")
        frame = min(step, len(self.plan.state) - 1)
        sustain = step < len(self.trajectory) and bool(self.trajectory.sustain[step])
        return self.actor.act(self.plan, frame, joint_positions, sustain)

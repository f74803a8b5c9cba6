"""What a policy node sees of the graph: states joined into one observation per (episode, step).

The sim publishes KeyboardState (episode, step) and JointState with the same header stamp; the
score publishes GoalWindow (episode, step); the previous step's RewardTerms complete the
observation when it includes the previous action and reward. A step is ready when all its parts
are there; parts arrive in any order. Parts that never complete a step are forgotten oldest
first, by arrival: a sim started again begins again at episode 0, step 0, stamp 0, below what
the old one left. No rclpy here: messages are read by attribute.

A stamp does not name one state: the final state of an episode and step 0 of the next share
the sim time of that instant. Each topic keeps its order, so the n-th distinct keyboard state of
a stamp takes the n-th distinct joint state of that stamp; a state published again (the same
step, the same joints) counts once. The latest step of a stamp seen again (a sim started again
at that stamp) takes the newest joints of the stamp.
"""

from dataclasses import dataclass, field

import numpy as np

from piano_graph.joining import RecentArrivals, stamp_ns
from piano_sim.goal import goal_window
from piano_sim.observation import build_observation

KEPT_PARTS = 64


@dataclass
class StampStates:
    """The distinct states published at one stamp, each stream in its arrival order."""

    keys: list = field(default_factory=list)  # (episode, step) of its keyboard states
    joints: list = field(default_factory=list)  # its joint positions
    asking: tuple | None = None  # the latest step, seen again: it takes newer joints


@dataclass
class StepState:
    """The parts of one step's observation as they arrive."""

    keyboard: object = None
    joints: np.ndarray | None = None
    goal: dict | None = None


class ObservationJoiner:
    """Joins the graph's streams into observations, in the env's own layout and builder.

    Args:
        joint_names: the order of joint positions the observation wants (right hand, then left).
        with_action_reward: the observation includes the previous command and reward.
        action_dim: the size of a command, for the zero "previous command" of step 0.
        kept_parts: steps (and stamps) whose parts wait for the rest; older ones are forgotten.
            A lockstep player needs few; a listener outside the loop, whose topics may arrive
            far apart, needs as many as its subscriptions queue.
    """

    def __init__(self, joint_names, with_action_reward=False, action_dim=45,
                 kept_parts=KEPT_PARTS):  # fmt: skip
        self.joint_names = tuple(joint_names)
        self.with_action_reward = with_action_reward
        self.action_dim = action_dim
        self._joint_index = None
        # parts of steps that never complete (the sim stopped, a state published again after
        # its answer) are forgotten after these many newer ones
        self._steps = RecentArrivals(kept_parts)
        self._stamps = RecentArrivals(kept_parts)
        self._rewards = RecentArrivals(kept_parts)
        self.last_command = {}  # episode -> the command of its last answered step

    def add_keyboard(self, msg):
        key = (msg.episode, msg.step)
        state = self._step(key)
        state.keyboard = msg
        at = self._at(msg.header.stamp)
        if key not in at.keys:
            at.keys.append(key)
            index = len(at.keys) - 1
        elif key == at.keys[-1]:
            at.asking = key
            index = max(len(at.keys), len(at.joints)) - 1
        else:
            index = at.keys.index(key)
        if 0 <= index < len(at.joints):
            state.joints = at.joints[index]

    def add_joint_state(self, msg):
        if self._joint_index is None or len(msg.name) != len(self._joint_index):
            position = {name: i for i, name in enumerate(msg.name)}
            missing = [name for name in self.joint_names if name not in position]
            if missing:
                raise ValueError(f"joint_states lacks joints {missing[:4]}...")
            self._joint_index = np.array([position[name] for name in self.joint_names])
        joints = np.asarray(msg.position, dtype=np.float64)[self._joint_index]
        at = self._at(msg.header.stamp)
        if any(np.array_equal(joints, known) for known in at.joints):
            return  # a state published again
        at.joints.append(joints)
        index = len(at.joints) - 1
        key = at.keys[index] if index < len(at.keys) else at.asking
        state = self._steps.get(key) if key is not None else None
        if state is not None:
            state.joints = joints

    def add_goal(self, msg, arrays):
        self._step((msg.episode, msg.step)).goal = arrays

    def add_reward(self, msg):
        self._rewards.put((msg.episode, msg.step), msg.total)

    def ready(self):
        """(episode, step, observation dict, joint positions (J,) float64 in ``joint_names``
        order, as the JointState gave them) of every step whose parts are all there."""
        out = []
        for key, state in sorted(self._steps.items()):
            if state.keyboard is None or state.joints is None or state.goal is None:
                continue
            episode, step = key
            previous_action = previous_reward = None
            if self.with_action_reward:
                if step > 0 and (episode, step - 1) not in self._rewards:
                    continue
                previous_action = self.last_command.get(episode)
                if step == 0 or previous_action is None:
                    previous_action = np.zeros(self.action_dim)
                previous_reward = self._rewards.pop((episode, step - 1), 0.0)
            half = len(self.joint_names) // 2
            observation = build_observation(
                goal_window(state.goal["keys"], state.goal["sustain"]),
                state.goal["fingering"],
                np.asarray(state.keyboard.key_state),
                state.keyboard.sustain_state,
                state.joints[:half],
                state.joints[half:],
                previous_action,
                previous_reward,
            )
            self._steps.pop(key)
            out.append((episode, step, observation, state.joints))
        return out

    def _at(self, stamp) -> StampStates:
        key = stamp_ns(stamp)
        states = self._stamps.get(key)
        return states if states is not None else self._stamps.put(key, StampStates())

    def _step(self, key) -> StepState:
        state = self._steps.get(key)
        return state if state is not None else self._steps.put(key, StepState())

"""Replay transitions from the graph's streams (live topics or a recorded bag).

Observation k joins KeyboardState k, the JointState of the same stamp and GoalWindow k (the
policy node's own join, so the learner sees what the actor saw); action k is HandCommand k
mapped back to canonical [-1, 1]; reward k is RewardTerms k. Episode e's transitions enter the
replay in step order once the next observation (or the episode's END) is known; the final
state after the last step closes the episode. The topics may interleave in any way, each in
its own order (as DDS delivers a publisher's topic, and a bag records it). A recording that
started late or was cut short still gives the transitions it holds whole (see `flush`);
:func:`load_bag` feeds a recorded bag (no ROS needed).
"""

from collections import Counter

import numpy as np

from piano_eval.bag import BagError, DecodedMessages
from piano_graph import topics
from piano_graph.goal_message import goal_window_arrays
from piano_graph.topics import DEFAULT_NAMESPACE, END_EVENT
from piano_policy.graph_state import ObservationJoiner
from piano_policy.replay import ReplayBuffer
from piano_sim.actions import actuator_to_canonical
from piano_sim.observation import flatten_observation

# Steps whose parts the assembler's join keeps waiting: as many as the learner's subscriptions
# queue (its topics may arrive thousands of messages apart when its executor is behind).
KEPT_STEPS = 5000
PARTS = ("observation", "command", "reward")  # of a step, as the assembler joins them
# the graph's stream -> (message type, the assembler's method that takes it)
STREAMS = {
    stream: (topics.TYPES[stream], method)
    for stream, method in (
        (topics.JOINT_STATES, "add_joint_state"),
        (topics.KEYBOARD, "add_keyboard"),
        (topics.GOAL, "add_goal"),
        (topics.COMMAND, "add_command"),
        (topics.REWARD, "add_reward"),
        (topics.EPISODE, "add_episode"),
    )
}


def to_canonical(command: np.ndarray, ctrl_range: np.ndarray) -> np.ndarray:
    """An actuator command as the canonical action it is learned as, clipped to [-1, 1]."""
    return np.clip(actuator_to_canonical(command, ctrl_range), -1.0, 1.0)


class TransitionAssembler:
    """Feeds one replay stream with the transitions of the episodes it is shown.

    Args:
        replay: a piano_policy.replay.ReplayBuffer.
        joint_names: the observation's joint order (right hand, then left).
        ctrl_range: (A, 2) actuator ranges, to map commands back to canonical actions.
        stream: the replay stream to feed.
    """

    def __init__(self, replay, joint_names, ctrl_range, stream=0):
        if "action" in dict(replay.layout.parts):
            raise ValueError("learning from the graph's streams needs an observation without the "
                             "previous action and reward")  # fmt: skip
        self.replay = replay
        self.stream = stream
        self.ctrl_range = np.asarray(ctrl_range)
        self.joiner = ObservationJoiner(
            joint_names, action_dim=len(self.ctrl_range), kept_parts=KEPT_STEPS
        )
        self.observations = {}
        self.actions = {}
        self.rewards = {}
        self.ends = {}
        self.episode = None
        self.next_step = 0
        self.transitions = 0
        self.episodes = 0
        self.received = 0
        """Steps whose reward arrived (the sim publishes one per step)."""
        self._played = {}  # episode -> steps known played: END's step, else the last reward's
        self._ended = set()
        self._stored = {}  # episode -> its transitions in the replay
        self._latest = {}  # part -> the highest (episode, step) its topic delivered
        self.missing = Counter()
        """Why the stream was cut, by the part a step lacked (observation, command, reward,
        next state)."""
        self._open = False  # the last step stored waits for its next observation
        self._flushing = False
        self._finished = -1  # episodes up to this one are done; late parts of them are dropped

    def add_joint_state(self, msg):
        self.joiner.add_joint_state(msg)
        self._collect()

    def add_keyboard(self, msg):
        self.joiner.add_keyboard(msg)
        self._collect()

    def add_goal(self, msg):
        self.joiner.add_goal(msg, goal_window_arrays(msg))
        self._collect()

    def add_command(self, msg):
        command = np.asarray(msg.position, dtype=np.float64)
        if command.shape == (len(self.ctrl_range),) and np.isfinite(command).all():
            canonical = to_canonical(command, self.ctrl_range)
            self.actions[(msg.episode, msg.step)] = canonical.astype(np.float32)
        self._delivered("command", (msg.episode, msg.step))
        self._feed()

    def add_reward(self, msg):
        self.received += 1
        if msg.episode not in self._ended:
            self._played[msg.episode] = max(self._played.get(msg.episode, 0), msg.step + 1)
        if msg.episode > self._finished:
            self.rewards[(msg.episode, msg.step)] = float(msg.total)
        self._delivered("reward", (msg.episode, msg.step))
        self._feed()

    def add_episode(self, msg):
        if msg.event == END_EVENT:
            self._ended.add(msg.episode)
            self._played[msg.episode] = msg.step
            if msg.episode > self._finished:
                self.ends[msg.episode] = (msg.step, bool(msg.terminated))
        self._delivered("episode", (msg.episode, msg.event))
        self._feed()

    @property
    def published(self):
        """Transitions the graph played, as far as known: each ended episode's END step, and
        the steps of the others up to the last reward seen."""
        return sum(self._played.values())

    @property
    def dropped(self):
        """Transitions of finished episodes (ended, moved on from or flushed) that did not
        reach the replay."""
        return sum(
            steps - self._stored.get(episode, 0)
            for episode, steps in self._played.items()
            if episode <= self._finished
        )

    def flush(self):
        """No more messages will come (the end of a bag): skip the steps that lack a part."""
        self._flushing = True
        try:
            self._feed()
        finally:
            self._flushing = False

    def _collect(self):
        for episode, step, observation, _ in self.joiner.ready():
            if episode > self._finished:
                self.observations[(episode, step)] = flatten_observation(observation)
            self._delivered("observation", (episode, step))
        self._feed()

    def _feed(self):
        while True:
            if self.episode is None and not self._start_next_episode():
                return
            key = (self.episode, self.next_step)
            end = self.ends.get(self.episode)
            if end is not None and self.next_step == end[0]:
                final = self.observations.pop(key, None)
                if final is None and not self._lost("observation", key):
                    return  # the final state may still be on its way
                self._cut(final)
                self.episodes += 1
                self._forget(self.episode)
                self.episode = None
                continue
            parts = (self.observations.get(key), self.actions.get(key), self.rewards.get(key))
            missing = self._missing(parts, end)
            if not all(lost for _, lost in missing):
                return  # a part is still on its way
            if any(name != "end" for name, _ in missing):
                self.missing.update(name for name, _ in missing)
                self._skip_gap()
                continue
            # complete (if the END is lost, the step is the last of a truncated episode)
            terminal = end is not None and end[1] and self.next_step + 1 == end[0]
            obs, action, reward = parts
            self.replay.add(self.stream, obs, action, reward, 0.0 if terminal else 1.0)
            self._open = True
            for table in (self.observations, self.actions, self.rewards):
                del table[key]
            self.transitions += 1
            self._stored[self.episode] = self._stored.get(self.episode, 0) + 1
            self.next_step += 1

    def _missing(self, parts, end):
        """What the current step lacks, each with whether it is lost for good: its observation,
        command or reward, the next state, and (for its discount) whether that next state is
        the episode's last ("end": the END, or the next step's reward if the episode went on).

        Each topic delivers in order, so a part is lost once its topic has delivered a later
        one; the topics are not ordered among themselves (a backlogged executor may deliver one
        topic's messages far ahead of another's)."""
        episode, step = self.episode, self.next_step
        missing = [(name, self._lost(name, (episode, step)))
                   for name, part in zip(PARTS, parts) if part is None]  # fmt: skip
        following = (episode, step + 1)
        if following not in self.observations:
            missing.append(("next state", self._lost("observation", following)))
        elif end is None and following not in self.rewards:
            # a later reward of this episode says it went on; only the END says how it ended
            went_on = episode == self._latest.get("reward", following)[0] and self._lost(
                "reward", following
            )
            missing.append(("end", went_on or self._lost("episode", (episode, END_EVENT))))
        return missing

    def _delivered(self, part, key):
        self._latest[part] = max(self._latest.get(part, key), key)

    def _lost(self, part, key):
        """Whether ``part`` of ``key`` (episode, step) will never come: the end of a bag, or its
        topic has delivered a later one."""
        return self._flushing or self._latest.get(part, key) > key

    def _cut(self, final):
        """Ends the stream's run of steps: ``final`` (None: unknown) follows the last one."""
        if self._open and final is not None:
            self.replay.close(self.stream, final)
        elif self._open:  # the last step stored has no next observation: it is lost
            self.replay.abandon(self.stream)
            self.transitions -= 1
            self._stored[self.episode] -= 1
        self._open = False

    def _skip_gap(self):
        """Cut the stream at the incomplete step (its observation, if known, follows the last
        step stored); go on at the episode's next observation."""
        self._cut(self.observations.pop((self.episode, self.next_step), None))
        later = sorted(s for e, s in self.observations if e == self.episode and s > self.next_step)
        if later:
            self.next_step = later[0]
        else:
            self._forget(self.episode)
            self.episode = None

    def _start_next_episode(self):
        """Start the oldest episode at step 0, or at its first observation once the earlier
        ones are lost."""
        if not self.observations:
            return False
        episode, step = min(self.observations)
        self.episode, self.next_step = episode, 0
        if step > 0 and not self._lost("observation", (episode, 0)):
            self.episode = None  # its first steps may still be on their way
            return False
        self.next_step = step
        return True

    def _forget(self, episode):
        self._finished = max(self._finished, episode)
        for table in (self.observations, self.actions, self.rewards):
            for key in [k for k in table if k[0] <= episode]:
                del table[key]
        self.ends.pop(episode, None)


def stream_topics(namespace: str = DEFAULT_NAMESPACE) -> dict[str, tuple[str, str]]:
    """The graph's topics in ``namespace``: full name -> (message type, assembler method)."""
    return {topics.full_name(name, namespace): stream for name, stream in STREAMS.items()}


def load_bag(bag, assembler: TransitionAssembler, namespace: str = DEFAULT_NAMESPACE):
    """Feeds the transitions of a recorded bag of the graph to ``assembler``, then flushes it.

    Args:
        bag: a rosbag2 MCAP bag (directory or file) of the graph's topics.
        assembler: the assembler that feeds the replay.
        namespace: the graph's namespace in the bag.

    Returns:
        (transitions added, damage): damage says what is unreadable in the bag (None when the
        whole bag was read; the transitions before the damage are kept).

    Raises:
        BagError: the bag cannot be read, a topic has another type, or it gives no transition.
    """
    topics = stream_topics(namespace)
    methods = {topic: getattr(assembler, method) for topic, (_, method) in topics.items()}
    before = assembler.transitions
    messages = DecodedMessages(bag, {topic: kind for topic, (kind, _) in topics.items()})
    for topic, msg in messages:
        methods[topic](msg)
    assembler.flush()
    added = assembler.transitions - before
    if added == 0:
        raise BagError(f"{bag}: no complete transition (it needs {', '.join(topics)})")
    return added, messages.damage


def load_demonstrations(
    bags, layout, joint_names, ctrl_range, capacity: int, namespace: str = DEFAULT_NAMESPACE
) -> tuple[ReplayBuffer, list[tuple[str, int, str | None]]]:
    """A replay of its own holding the transitions of recorded bags (e.g. the expert's).

    Args:
        bags: the bags, each to a stream of its own (every bag numbers its episodes from 0).
        layout, joint_names, ctrl_range: the learner's observation layout, joint order and
            actuator ranges.
        capacity: transitions the replay holds.
        namespace: the graph's namespace in the bags.

    Returns:
        The replay, and (bag, transitions, damage) of each bag (see :func:`load_bag`).

    Raises:
        BagError: a bag is unreadable or gives no transition.
    """
    replay = ReplayBuffer(layout, len(ctrl_range), capacity, len(bags))
    loaded = [
        (str(bag), *load_bag(bag, TransitionAssembler(replay, joint_names, ctrl_range, i),
                             namespace))
        for i, bag in enumerate(bags)
    ]  # fmt: skip
    return replay, loaded

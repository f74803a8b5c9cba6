"""Joining the graph's streams on (episode, step) and header stamps, as every player does.

Free of rclpy: messages are read by attribute.
"""


def stamp_ns(stamp) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class RecentArrivals:
    """A mapping that keeps only its ``capacity`` latest arrivals.

    It forgets the oldest arrival, not the smallest key: the stamps and steps of a sim started
    again are below those of the sim before it, and they are the newest.
    """

    def __init__(self, capacity: int):
        self.capacity = capacity
        self._items = {}

    def put(self, key, value):
        """Stores ``value`` as the latest arrival (again, if ``key`` was there); returns it."""
        self._items.pop(key, None)
        self._items[key] = value
        while len(self._items) > self.capacity:
            del self._items[next(iter(self._items))]
        return value

    def get(self, key, default=None):
        return self._items.get(key, default)

    def pop(self, key, default=None):
        return self._items.pop(key, default)

    def values(self):
        return self._items.values()

    def items(self):
        return self._items.items()

    def clear(self):
        self._items.clear()

    def __contains__(self, key):
        return key in self._items

    def __len__(self):
        return len(self._items)


def is_restart(last_answer, keyboard) -> bool:
    """Whether ``keyboard`` (a KeyboardState) comes from a sim started again: its (episode,
    step) is below that of the last command answered, which a running sim never goes back to."""
    if last_answer is None:
        return False
    return (keyboard.episode, keyboard.step) < (last_answer.episode, last_answer.step)

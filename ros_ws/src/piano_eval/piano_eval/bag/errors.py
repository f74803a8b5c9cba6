"""Exceptions and damage reports of the bag I/O."""

from dataclasses import dataclass


class BagError(Exception):
    """Base class of every error raised by :mod:`piano_eval.bag`."""


class BagFormatError(BagError):
    """The path is not a bag (no MCAP file, wrong magic, wrong profile)."""


class BagTopicError(BagError):
    """A topic a reader needs is missing from a bag, or has another type or encoding."""


class MessageDefinitionError(BagError):
    """A message type name is invalid or its definition cannot be found or parsed."""


@dataclass(frozen=True)
class BagDamage:
    """What is wrong with a bag file that could only be read in part.

    Attributes:
        file: the MCAP file.
        offset: byte offset of the first unreadable record.
        reason: what is wrong there.
        messages_read: how many messages of the file were readable before it.
    """

    file: str
    offset: int
    reason: str
    messages_read: int

    def __str__(self) -> str:
        return (
            f"{self.file}: {self.reason} at byte {self.offset}; "
            f"the {self.messages_read} messages before it are readable"
        )


class BagDamagedError(BagError):
    """Raised by strict reading after the readable prefix of a damaged bag has been yielded."""

    def __init__(self, damage: BagDamage):
        super().__init__(str(damage))
        self.damage = damage


class BagDamagedWarning(UserWarning):
    """Warns that a bag is damaged (truncated or corrupt); only its prefix was read."""

    def __init__(self, damage: BagDamage):
        super().__init__(str(damage))
        self.damage = damage

"""rosbag2-compatible MCAP bags without ROS: write, read (also damaged files), recover, info.

A bag is a directory holding ``<name>_0.mcap`` and ``metadata.yaml``, laid out as rosbag2
(Jazzy, metadata version 9) writes it, so ``ros2 bag``, rosbags and the MCAP libraries read it.
Messages are raw CDR bytes. Nothing here imports rclpy.
"""

from .decode import DecodedMessages
from .errors import (
    BagDamage,
    BagDamagedError,
    BagDamagedWarning,
    BagError,
    BagFormatError,
    BagTopicError,
    MessageDefinitionError,
)
from .layout import TopicInfo, bag_files
from .msgdef import MessageSchema, full_type_name, message_schema, type_hash
from .qos import INFINITE_DURATION, QosProfile, qos_profiles_from_yaml, qos_profiles_to_yaml
from .reader import BagInfo, BagMessage, info, read_messages, read_so_far
from .recover import RecoverReport, recover
from .writer import COMPRESSIONS, BagWriter

__all__ = [
    "COMPRESSIONS",
    "INFINITE_DURATION",
    "BagDamage",
    "BagDamagedError",
    "BagDamagedWarning",
    "BagError",
    "BagFormatError",
    "BagTopicError",
    "BagInfo",
    "BagMessage",
    "BagWriter",
    "DecodedMessages",
    "MessageDefinitionError",
    "MessageSchema",
    "QosProfile",
    "RecoverReport",
    "TopicInfo",
    "bag_files",
    "full_type_name",
    "info",
    "message_schema",
    "qos_profiles_from_yaml",
    "qos_profiles_to_yaml",
    "read_messages",
    "read_so_far",
    "recover",
    "type_hash",
]

"""The exact CDR bytes of rclpy messages, serialized by rosbags, for tests that write bags.

``rclpy.serialization.serialize_message`` returns the middleware's estimated buffer, which can
end in junk that strict readers (rosbags) reject; what the recorder takes from DDS is exact.
The tests build their messages with rclpy, as the nodes do, and serialize them here: rosbags
knows the Jazzy types and registers piano_interfaces from its ``.msg`` sources.
"""

from pathlib import Path

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

INTERFACES = Path(__file__).resolve().parents[2] / "piano_interfaces" / "msg"
# numpy's names of the ROS primitives whose names it lacks
_DTYPES = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "octet": np.uint8}


def _typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    for path in sorted(INTERFACES.glob("*.msg")):
        store.register(get_types_from_msg(path.read_text(), f"piano_interfaces/msg/{path.stem}"))
    return store


TYPESTORE = _typestore()


def type_name(message) -> str:
    """The ``pkg/msg/Type`` name of an rclpy message."""
    return f"{type(message).__module__.split('.')[0]}/msg/{type(message).__name__}"


def cdr_bytes(message) -> bytes:
    """The exact CDR bytes of an rclpy message, encapsulation header included."""
    name = type_name(message)
    return bytes(TYPESTORE.serialize_cdr(_as_rosbags(message, name), name))


def _as_rosbags(message, name: str):
    kinds = dict(TYPESTORE.fielddefs[name][1])
    fields = message.get_fields_and_field_types()  # none for an empty message: rosbags pads it
    values = {field: _value(getattr(message, field), kinds[field]) for field in fields}
    return TYPESTORE.types[name](**values)


def _value(value, kind):
    nodetype, detail = kind
    if nodetype == Nodetype.NAME:
        return _as_rosbags(value, detail)
    if nodetype == Nodetype.BASE:
        return _byte(value)
    (element_nodetype, element), _ = detail  # an array or a sequence
    if element_nodetype == Nodetype.NAME:
        return [_as_rosbags(v, element) for v in value]
    if element[0] in ("string", "wstring"):
        return list(value)
    return np.array([_byte(v) for v in value], _DTYPES.get(element[0], element[0]))


def _byte(value):
    return value[0] if isinstance(value, bytes) else value  # rclpy's byte: a bytes of one

"""cdr_bytes: the tests' messages serialized by rosbags are the exact CDR that ROS reads."""

import sys
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterValue
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState, PointCloud2, PointField
from std_msgs.msg import Empty, Float32MultiArray, MultiArrayDimension, MultiArrayLayout, String

from piano_eval.bag import type_hash

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cdr_bytes import TYPESTORE, cdr_bytes  # noqa: E402


def stamped(message, frame: str):
    message.header.frame_id = frame
    message.header.stamp.sec = 12
    return message


MESSAGES = [
    JointState(),
    JointState(name=["a"]),
    JointState(name=["rh_WRJ2", "rh_WRJ1"], position=[0.5, -1.0]),
    stamped(JointState(name=["x"], position=[1.0], velocity=[2.0], effort=[3.0]), "odd"),
    String(),
    String(data="ab"),
    String(data="abcdefg"),
    Empty(),
    stamped(Imu(), "imu_link"),
    stamped(PoseWithCovarianceStamped(), "map"),
    Float32MultiArray(
        layout=MultiArrayLayout(dim=[MultiArrayDimension(label="steps", size=11, stride=968)]),
        data=[1.0] * 5,
    ),
    DiagnosticArray(
        status=[
            DiagnosticStatus(level=b"\x01", name="sim", values=[KeyValue(key="k", value="v")]),
            DiagnosticStatus(name="policy"),
        ]
    ),
    stamped(
        PointCloud2(
            fields=[PointField(name="x", offset=0, datatype=7, count=1)],
            is_bigendian=False,
            data=bytes(range(13)),
            is_dense=True,
        ),
        "cloud",
    ),
    ParameterEvent(
        node="/piano/sim",
        new_parameters=[
            Parameter(
                name="seed",
                value=ParameterValue(type=2, integer_value=3, double_array_value=[0.5, 1.5]),
            )
        ],
    ),
]


def custom_messages():
    from piano_interfaces.msg import EpisodeEvent, GoalWindow, HandCommand, KeyboardState

    state = KeyboardState(step=3, sustain_state=0.5, sustain_activation=True)
    state.key_activation[39] = True
    state.key_state[39] = 0.75
    return [
        GoalWindow(keys=[True] * 880, sustain=[False] * 11, piece="Twinkle Twinkle"),
        GoalWindow(fingering=[True] + [False] * 9, key_fingers=[-1] * 87 + [9]),
        HandCommand(position=[0.25] * 45),
        state,
        EpisodeEvent(event=EpisodeEvent.END, step=7, seed=-3, reason="wrong press"),
    ]


@pytest.mark.parametrize("message", MESSAGES + custom_messages(), ids=lambda m: type(m).__name__)
def test_rclpy_reads_the_message_back_from_exactly_its_bytes(message):
    exact = cdr_bytes(message)
    assert deserialize_message(exact, type(message)) == message
    with pytest.raises(Exception, match="failed to deserialize"):  # the bytes end with it
        deserialize_message(exact[:-1], type(message))


def test_serialize_message_leaves_junk_that_the_exact_bytes_lack():
    # 4 header, 13 Header, then a 4-byte count per sequence (aligned)
    assert len(serialize_message(JointState())) > len(cdr_bytes(JointState())) == 36


def test_piano_interfaces_come_from_the_sources_the_package_was_built_from():
    for name in ("EpisodeEvent", "GoalWindow", "HandCommand", "KeyboardState", "Metrics"):
        full = f"piano_interfaces/msg/{name}"
        assert TYPESTORE.hash_rihs01(full) == type_hash(full)

"""nodes.cdr: the struct decoder of serialized JointStates gives what rclpy's deserializer gives."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("rclpy")

from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from dc_servo_friction.nodes.cdr import WireJointState, decode_joint_state

#: ROS strings are C strings: no NUL inside.
# A ROS string is UTF-8 without NUL: no lone surrogates (rclpy cannot encode them, so no message holds one).
text = st.text(alphabet=st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=12)
doubles = st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), max_size=4)


def _same(a: list[float], b: object) -> bool:
    b = list(b)  # type: ignore[call-overload]
    return len(a) == len(b) and all((math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a, b, strict=True))


@settings(max_examples=300, deadline=None)
@given(
    sec=st.integers(-(2**31), 2**31 - 1),
    nanosec=st.integers(0, 2**32 - 1),
    frame_id=text,
    names=st.lists(text, max_size=3),
    position=doubles,
    velocity=doubles,
    effort=doubles,
)
def test_the_decoder_reads_every_joint_state_as_rclpy_does(  # noqa: PLR0917 - hypothesis draws each field
    sec: int,
    nanosec: int,
    frame_id: str,
    names: list[str],
    position: list[float],
    velocity: list[float],
    effort: list[float],
) -> None:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nanosec, frame_id
    m.name, m.position, m.velocity, m.effort = names, position, velocity, effort
    got = decode_joint_state(serialize_message(m))
    assert isinstance(got, WireJointState)  # the fast path, not the fallback
    assert (got.header.stamp.sec, got.header.stamp.nanosec, got.header.frame_id) == (sec, nanosec, frame_id)
    assert got.name == names
    assert _same(got.position, position) and _same(got.velocity, velocity) and _same(got.effort, effort)


def test_unusual_bytes_go_to_rclpy_which_decides() -> None:
    m = JointState()
    m.name, m.position = ["motor"], [1.0]
    data = serialize_message(m)
    big_endian = b"\x00\x00" + data[2:]
    for bad in (data[:20], big_endian):  # truncated; a big-endian header over little-endian data
        with pytest.raises(Exception):  # noqa: B017 - rclpy's deserializer decides, as before nodes.cdr
            decode_joint_state(bad)
    assert decode_joint_state(data).position == [1.0]

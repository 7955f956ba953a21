"""A JointState from its serialized bytes (CDR, little endian) in a few microseconds, without rclpy's conversion.

Every node takes its JointStates serialized (nodes.base.ServoNode.subscribe_joint_states). rclpy's
``deserialize_message`` builds the message through its C extension and Python objects: about 20 µs
here, four to five times per period in a composed process, two of them on the loop's critical path.
:func:`decode_joint_state` reads the same bytes with ``struct`` into a :class:`WireJointState`,
which has the attributes the nodes read (``header.stamp.sec``/``nanosec``, ``header.frame_id``,
``name``, ``position``, ``velocity``, ``effort``), in about 5 µs. Anything it does not expect (another
encapsulation, a length past the end) goes to rclpy's deserializer instead, so the result is never a
guess: ``test/nodes/test_cdr.py`` checks both against each other on generated messages.

The layout (XCDR1, ``sensor_msgs/JointState``), offsets from the end of the 4-byte encapsulation header:
int32 sec, uint32 nanosec, string frame_id (uint32 length with the NUL, bytes, NUL), sequence<string>
name, then sequence<double> position, velocity and effort: a uint32 count, padding to a multiple of 8
before the first double. A string starts at a multiple of 4.
"""

from __future__ import annotations

import struct
from typing import Any

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

#: CDR little endian, no options: what Fast DDS writes here.
_CDR_LE = b"\x00\x01\x00\x00"
_HEADER = struct.Struct("<iII")  # sec, nanosec, frame_id length
_U32 = struct.Struct("<I")


class WireStamp:
    """``builtin_interfaces/Time``: seconds and nanoseconds."""

    __slots__ = ("nanosec", "sec")

    def __init__(self, sec: int, nanosec: int) -> None:
        """The stamp sec + nanosec."""
        self.sec = sec
        self.nanosec = nanosec


class WireHeader:
    """``std_msgs/Header``: stamp and frame_id."""

    __slots__ = ("frame_id", "stamp")

    def __init__(self, stamp: WireStamp, frame_id: str) -> None:
        """The header of a decoded message."""
        self.stamp = stamp
        self.frame_id = frame_id


class WireJointState:
    """A decoded JointState: what the nodes read of one, as plain Python lists."""

    __slots__ = ("effort", "header", "name", "position", "velocity")

    def __init__(
        self, header: WireHeader, name: list[str], position: list[float], velocity: list[float], effort: list[float]
    ) -> None:
        """The decoded fields."""
        self.header = header
        self.name = name
        self.position = position
        self.velocity = velocity
        self.effort = effort


def _string(data: bytes, o: int) -> tuple[str, int]:
    """The string at payload offset ``o`` (aligned to 4) and the offset after it."""
    o = (o + 3) & ~3
    (n,) = _U32.unpack_from(data, o + 4)
    if n < 1 or data[o + 8 + n - 1] != 0:
        raise ValueError("not a CDR string")
    return data[o + 8 : o + 8 + n - 1].decode(), o + 4 + n


def _decode(data: bytes) -> WireJointState:
    if data[:4] != _CDR_LE:
        raise ValueError("not little-endian CDR")
    sec, nanosec, _ = _HEADER.unpack_from(data, 4)
    frame_id, o = _string(data, 8)
    o = (o + 3) & ~3
    (count,) = _U32.unpack_from(data, o + 4)
    o += 4
    names = []
    for _ in range(count):
        name, o = _string(data, o)
        names.append(name)
    arrays: list[list[float]] = []
    for _ in range(3):
        o = (o + 3) & ~3
        (n,) = _U32.unpack_from(data, o + 4)
        o += 4
        if n:
            o = (o + 7) & ~7
            arrays.append(list(struct.unpack_from(f"<{n}d", data, o + 4)))
            o += 8 * n
        else:
            arrays.append([])
    return WireJointState(WireHeader(WireStamp(sec, nanosec), frame_id), names, *arrays)


def decode_joint_state(data: bytes) -> Any:
    """The JointState serialized in ``data``: a :class:`WireJointState`; rclpy's message where the bytes are unusual."""
    try:
        return _decode(data)
    except (ValueError, IndexError, struct.error, UnicodeDecodeError):
        return deserialize_message(data, JointState)

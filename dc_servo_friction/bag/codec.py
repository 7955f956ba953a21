"""CDR of the contract's fixed-shape messages: one-joint JointState, Clock, DiagnosticArray (no rclpy).

The JointState codec works on precomputed byte offsets, fast enough for a 1 kHz run of seven topics;
everything else goes through the ROS 2 Jazzy typestore of rosbags.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.records import DiagnosticSample
from dc_servo_friction.contract import DIAGNOSTIC_ARRAY, JOINT_NAME, JOINT_STATE

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: The value fields of a JointState, in the order :meth:`JointStateCodec.decode` returns them.
JOINT_FIELDS: tuple[str, ...] = ("position", "velocity", "effort")
_TIME_LE = struct.Struct("<iI")
_TIME_BE = struct.Struct(">iI")


def leading_stamp_ns(data: bytes | memoryview, default: int) -> int:
    """The ``builtin_interfaces/Time`` that a serialized message begins with [ns], else ``default``.

    Args:
        data: CDR bytes: a 4-byte encapsulation header (little or big endian), then ``int32 sec`` and
            ``uint32 nanosec``.
        default: Returned for bytes too short to hold a stamp.
    """
    if len(data) < 12:
        return default
    sec, nanosec = (_TIME_LE if data[1] & 1 else _TIME_BE).unpack_from(data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


def split_ns(stamp_ns: int) -> tuple[int, int]:
    """Split a stamp [ns] into ROS ``(sec, nanosec)``."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return sec, nanosec


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The ROS 2 Jazzy typestore (never ``Stores.LATEST``, which is a later distribution)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class JointStateCodec:
    """Serialises and parses one-joint JointState CDR with precomputed offsets.

    The layout is taken from the typestore's own serialisation of a template message (name
    ``motor``, empty frame_id, one value per array), so both agree byte for byte; messages of any
    other shape fall back to the typestore.
    """

    def __init__(self, joint: str = JOINT_NAME, frame_id: str = "") -> None:
        """Serialise the template and locate its stamp and value fields."""
        store = typestore()
        marks = (1.0e-301, 2.0e-301, 3.0e-301)
        raw = bytes(store.serialize_cdr(joint_state(0, *marks, joint=joint, frame_id=frame_id), JOINT_STATE))
        self.template = raw
        self.offsets = tuple(raw.index(struct.pack("<d", m)) for m in marks)
        self.size = len(raw)
        # Bytes that must match for the fast path: everything except stamp and values.
        self._mask = bytearray(raw)
        for off in (4, 8):
            self._mask[off : off + 4] = b"\0\0\0\0"
        for off in self.offsets:
            self._mask[off : off + 8] = b"\0" * 8
        self._mask_bytes = bytes(self._mask)

    def encode(self, stamp_ns: int, position: float, velocity: float, effort: float) -> bytes:
        """CDR bytes of a JointState at ``stamp_ns`` [ns] with one value per field."""
        buf = bytearray(self.template)
        sec, nsec = split_ns(stamp_ns)
        struct.pack_into("<iI", buf, 4, sec, nsec)
        p, v, e = self.offsets
        struct.pack_into("<d", buf, p, position)
        struct.pack_into("<d", buf, v, velocity)
        struct.pack_into("<d", buf, e, effort)
        return bytes(buf)

    def decode(self, data: bytes | memoryview) -> tuple[int, float, float, float]:
        """Parse ``(stamp_ns, position, velocity, effort)``; NaN for an empty array.

        Raises:
            BagError: The bytes are not a JointState.
        """
        raw = bytes(data)
        if len(raw) == self.size and raw[:4] == b"\x00\x01\x00\x00":
            masked = bytearray(raw)
            masked[4:12] = b"\0" * 8
            for off in self.offsets:
                masked[off : off + 8] = b"\0" * 8
            if bytes(masked) == self._mask_bytes:
                sec, nsec = struct.unpack_from("<iI", raw, 4)
                p, v, e = (struct.unpack_from("<d", raw, off)[0] for off in self.offsets)
                return sec * 1_000_000_000 + nsec, p, v, e
        try:
            msg: Any = typestore().deserialize_cdr(raw, JOINT_STATE)
        except Exception as exc:  # rosbags raises several types for corrupt CDR
            msg_text = f"corrupt JointState message ({type(exc).__name__}: {exc})"
            raise BagError(msg_text) from None
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        vals = []
        for name in JOINT_FIELDS:
            arr = getattr(msg, name)
            vals.append(float(arr[0]) if len(arr) else math.nan)
        return stamp, vals[0], vals[1], vals[2]


def joint_state(
    stamp_ns: int,
    position: float,
    velocity: float,
    effort: float,
    *,
    joint: str = JOINT_NAME,
    frame_id: str = "",
) -> Any:
    """Build a typestore JointState (one joint) stamped ``stamp_ns`` [ns]."""
    store = typestore()
    types = store.types
    sec, nsec = split_ns(stamp_ns)
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
    )
    arr = functools.partial(np.array, dtype=np.float64)
    return types[JOINT_STATE](
        header=header, name=[joint], position=arr([position]), velocity=arr([velocity]), effort=arr([effort])
    )


def encode_clock(stamp_ns: int) -> bytes:
    """CDR bytes of a rosgraph_msgs/Clock at ``stamp_ns`` [ns]."""
    sec, nsec = split_ns(stamp_ns)
    return b"\x00\x01\x00\x00" + struct.pack("<iI", sec, nsec)


def decode_clock(data: bytes) -> int:
    """Stamp [ns] of a rosgraph_msgs/Clock in CDR; -1 if the bytes are too short."""
    return leading_stamp_ns(data, -1)


def decode_diagnostics(bag: Path, msgs: Sequence[tuple[int, bytes]]) -> list[DiagnosticSample]:
    """Every DiagnosticStatus of ``(log_time_ns, cdr)`` DiagnosticArray messages, in stamp order.

    Raises:
        BagError: A message is not a DiagnosticArray (the text names ``bag`` and the message index).
    """
    out: list[DiagnosticSample] = []
    if not msgs:
        return out
    store = typestore()
    for j, (_, data) in enumerate(msgs):
        try:
            msg: Any = store.deserialize_cdr(data, DIAGNOSTIC_ARRAY)
        except Exception as exc:  # rosbags raises several types for corrupt CDR
            text = f"{bag}: diagnostics message {j}: corrupt DiagnosticArray ({type(exc).__name__})"
            raise BagError(text) from None
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        for status in msg.status:
            level = status.level
            out.append(
                DiagnosticSample(
                    stamp_ns=stamp,
                    name=str(status.name),
                    level=int(level[0] if isinstance(level, (bytes, bytearray)) else level),
                    message=str(status.message),
                    values={str(kv.key): str(kv.value) for kv in status.values},
                )
            )
    out.sort(key=lambda d: d.stamp_ns)
    return out

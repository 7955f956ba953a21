"""Messages of the nodes: QoS profiles, header stamps and the checks of the contract's JointStates.

* QoS of the data topics' publishers and of the readers that record them (:func:`data_qos`):
  reliable, keep-last, depth :data:`QOS_DEPTH` = 1000 (one second at 1 kHz). In lock-step the
  closed loop never has more than two samples in flight, so nothing is dropped; the depth is for
  readers that lag (the recorder): a reader may fall a whole second behind before a sample is lost.
* The followers (model, reference) need only the newest drive sample: they subscribe to
  ``drive/state`` with :func:`newest_qos` (reliable, keep-last 1). Whatever they did not take is
  replaced by the next sample, so a follower that falls behind skips to the present instead of
  working through a backlog.
* The loop's own inputs are read shallow: the drive's ``drive/command`` with :func:`input_qos`
  (keep-last :data:`INPUT_DEPTH`), the controller's ``drive/state`` with :func:`state_qos`
  (keep-last :data:`STATE_DEPTH`). A reader holds each sample of its history, and each sample whose
  fragments are arriving, whole in memory, so what a flood of oversized messages holds at once
  grows with the depth (measured in docs/faults.md, "Oversized messages"). The loop needs no more:
  in lock-step two samples are in flight; in real time the drive applies only the newest command,
  and the controller rides out a stall of STATE_DEPTH periods without losing a sample it must
  answer. The controller's ``model/state`` stays deep (:func:`data_qos`): the model publishes up to
  ``timing.model_lead`` + 1 samples at once, ahead of the drive.
* Every JointState is taken serialized and rejected by its length (:data:`MAX_JOINT_STATE_BYTES`)
  before it becomes Python objects
  (:meth:`~dc_servo_friction.nodes.base.ServoNode.subscribe_joint_states`). Memory freed after a
  flood returns to the system where the node's Fast DDS profile applies (docs/faults.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import JOINT_NAME, JOINT_STATE_FIELDS
from dc_servo_friction.core.timing import NS_PER_S

#: Depth of the reliable keep-last history of every data topic (see the module docstring).
QOS_DEPTH = 1000
#: Depth of the reliable keep-last history of the drive's drive/command (see the module docstring).
INPUT_DEPTH = 2
#: Depth of the reliable keep-last history of the controller's drive/state (see the module docstring).
STATE_DEPTH = 4
#: Longest serialized JointState a node deserializes [bytes]. A message of the contract (one joint,
#: at most two entries per field) takes under 200 bytes plus its frame_id; a longer one is rejected
#: by its length before it becomes Python objects.
MAX_JOINT_STATE_BYTES = 4096


def _reliable(depth: int) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def data_qos() -> QoSProfile:
    """QoS of state and command topics: reliable, volatile, keep-last :data:`QOS_DEPTH`."""
    return _reliable(QOS_DEPTH)


def input_qos() -> QoSProfile:
    """QoS of the drive's drive/command subscription: reliable, keep-last INPUT_DEPTH."""
    return _reliable(INPUT_DEPTH)


def state_qos() -> QoSProfile:
    """QoS of the controller's drive/state subscription: reliable, keep-last STATE_DEPTH."""
    return _reliable(STATE_DEPTH)


def epoch_qos() -> QoSProfile:
    """QoS of ``drive/epoch``: reliable, transient local, keep-last 1 (a late reader gets the epoch at once)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def newest_qos() -> QoSProfile:
    """QoS of a follower's ``drive/state`` subscription: reliable, volatile, keep-last 1 (the newest sample)."""
    return _reliable(1)


def time_ns(t: Any) -> int:
    """A ``builtin_interfaces/Time`` in ns."""
    return int(t.sec) * NS_PER_S + int(t.nanosec)


def stamp_of(msg: Any) -> int:
    """Header stamp [ns] of a stamped message."""
    return time_ns(msg.header.stamp)


def set_stamp(msg: Any, stamp: int) -> None:
    """Set the header stamp of ``msg`` to ``stamp`` [ns]."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS_PER_S)


def joint_state() -> JointState:
    """A JointState naming the contract's joint (reused for every publish of one topic)."""
    msg = JointState()
    msg.name = [JOINT_NAME]
    return msg


def check_joint_state(msg: JointState, required: Iterable[str], longest: Mapping[str, int] | None = None) -> str | None:
    """Return why ``msg`` is invalid, or None.

    Valid: name == [JOINT_NAME]; each required field has one entry (up to ``longest[field]`` where
    given); the other fields of :data:`~dc_servo_friction.contract.JOINT_STATE_FIELDS` are empty or
    have one entry; every entry is finite.
    """
    names = msg.name
    if len(names) != 1 or names[0] != JOINT_NAME:
        return f"name: wrong joint name {list(names)!r} (expected [{JOINT_NAME!r}])"
    for name in JOINT_STATE_FIELDS:
        values = getattr(msg, name)
        n = len(values)
        most = 1 if longest is None else longest.get(name, 1)
        if name in required:
            if not 1 <= n <= most:
                return f"length: {name} has {n} entries (expected {'1' if most == 1 else f'1 to {most}'})"
        elif n > 1:
            return f"length: {name} has {n} entries (expected 0 or 1)"
        for v in values:
            if not math.isfinite(v):
                return f"non-finite: {name} = {v!r}"
    return None

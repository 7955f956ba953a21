"""The topic contract between the nodes, the recorder and the analysis tools (no rclpy import).

Every topic carries messages stamped with the time of the sample they belong to: header stamp =
epoch + t_k, with t_k = k dt the sample time and the epoch the ROS time of the drive's sample 0, which
the drive publishes on ``drive/epoch`` (:func:`sample_time_ns`). In real time the epoch is the drive's
clock when its loop started, so stamps are ROS time; in lock-step it is 0, so stamps are the simulation
time that ``/clock`` carries. The sample index is k = round((stamp - epoch) / dt). JointState topics
name one joint, :data:`JOINT_NAME`. Names are relative, so ``--ros-args -r __ns:=/axis1`` runs a
second axis; the exceptions are :data:`ABSOLUTE_TOPICS` (``/clock``, ``/diagnostics``), which ROS tools
expect at the root whatever the node's namespace (a diagnostics status names its node fully qualified,
so the statuses of several axes aggregate on one topic).
"""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass
from typing import Any

from dc_servo_friction import strictjson

#: The one joint every JointState of the contract names.
JOINT_NAME = "motor"
#: The value fields of a contract JointState, in order; drive/state and model/state carry all three.
JOINT_STATE_FIELDS: tuple[str, ...] = ("position", "velocity", "effort")

#: ``drive/state`` effort entries: [armature current i_A [A], applied voltage [V]]. The second one is
#: the voltage the drive applied over the period that ended at the sample's stamp t_k, i.e. over
#: [t_k-1, t_k] (after its limit; 0 V in the safe state or while blocked). The controller's
#: compensation works on it, so it only ever sees voltages that were applied. Readers that take
#: effort[0] keep reading the current; a drive/state with one effort entry (an older bag) has no
#: report, and the controller then takes its own command u_k-2 for it.
DRIVE_STATE_EFFORT = ("current_a", "applied_voltage_v")
#: Largest number of entries per field of a valid ``drive/state`` (other fields: one).
DRIVE_STATE_LONGEST = {"effort": len(DRIVE_STATE_EFFORT)}

#: Start of the drive's ERROR line when its plant state went non-finite; the drive then exits with
#: :data:`EXIT_PLANT_FAULT` (it never publishes the non-finite state).
PLANT_FAULT = "PLANT FAULT"
#: Exit code of the drive after a plant fault.
EXIT_PLANT_FAULT = 3


def plant_fault_in(text: str) -> str | None:
    """The drive's plant-fault report in its log ``text`` (from :data:`PLANT_FAULT` on), None if absent."""
    for line in text.splitlines():
        at = line.find(PLANT_FAULT + ":")
        if at >= 0:
            return line[at:].strip()
    return None


#: Start of the line with a node's timing report (JSON) that every node prints at shutdown.
TIMING_JSON = "TIMING_JSON "
#: Start of the line the real-time drive prints on stdout once a diagnostics period: the in-time fraction of
#: the last second (``in_time 0.9731``), which `dc-servo run` shows with its progress.
IN_TIME_LINE = "in_time "
#: Start of the drive's log message once its loop starts (after all its peers are matched).
DRIVE_STARTED = "peers up: starting"
#: Diagnostics and timing-report key of a node hosted with others (composition): the nodes of its process,
#: space-separated. Its CPU figures (``cpu_us_per_sample``, ``cpu_cores``, ``cpu_s``) are that process's.
PROCESS_NODES_KEY = "process_nodes"


def timing_report_line(report: dict[str, Any]) -> str:
    """The :data:`TIMING_JSON` line of a timing report: strict JSON, a non-finite number written as null."""
    return TIMING_JSON + strictjson.dumps(report, sort_keys=True, default=str)


def _no_constant(name: str) -> Any:
    msg = f"{name} is not JSON"
    raise ValueError(msg)


def timing_report_in(text: str) -> dict[str, Any] | None:
    """The timing report a node printed at shutdown (its :data:`TIMING_JSON` line), None if absent.

    Raises:
        ValueError: The line is not strict JSON (``NaN``, ``Infinity``).
    """
    for line in text.splitlines():
        if line.startswith(TIMING_JSON):
            return dict(json.loads(line.removeprefix(TIMING_JSON), parse_constant=_no_constant))
    return None


def timing_reports_in(text: str) -> dict[str, dict[str, Any]]:
    """Every node's timing report in ``text``, by node name (a composed process prints one per node).

    Raises:
        ValueError: A line is not strict JSON (``NaN``, ``Infinity``).
    """
    out: dict[str, dict[str, Any]] = {}
    for line in text.splitlines():
        if line.startswith(TIMING_JSON):
            report = dict(json.loads(line.removeprefix(TIMING_JSON), parse_constant=_no_constant))
            out[str(report.get("node"))] = report
    return out


@dataclass(frozen=True)
class Topic:
    """One topic of the contract.

    Attributes:
        name: Relative topic name.
        type: ROS 2 message type, ``pkg/msg/Name``.
        content: What the fields mean, with units.
    """

    name: str
    type: str
    content: str


JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
CLOCK = "rosgraph_msgs/msg/Clock"
TIME = "builtin_interfaces/msg/Time"
#: The topic of the drive's epoch (latched: reliable, transient local, keep-last 1).
EPOCH_TOPIC = "drive/epoch"


def sample_time_ns(stamp_ns: int, epoch_ns: int) -> int:
    """Sample time t_k [ns] of a header stamp [ns], given the drive's epoch [ns] (see the module docstring)."""
    return stamp_ns - epoch_ns

TOPICS: tuple[Topic, ...] = (
    Topic("reference", JOINT_STATE, "position = theta_ref [rad], velocity = omega_ref [rad/s]"),
    Topic(
        "drive/state",
        JOINT_STATE,
        "measured theta [rad], omega [rad/s], effort = [armature current i_A [A], "
        "voltage applied over [t_k-1, t_k] [V]]",
    ),
    Topic("drive/command", JOINT_STATE, "effort = armature voltage u_A [V]; stamp = the sample it answers"),
    Topic(
        "drive/friction",
        JOINT_STATE,
        "effort = simulated LuGre friction torque F [N*m], mean over the period from the stamp",
    ),
    Topic("model/state", JOINT_STATE, "no-load model theta_0 [rad], omega_0 [rad/s], effort = i_A0 [A]"),
    Topic("model/command", JOINT_STATE, "effort = u_A0 [V], the no-load model's command"),
    Topic("controller/compensation", JOINT_STATE, "effort = u_comp [V]; position = tracking error [rad]"),
    Topic(
        "diagnostics",
        DIAGNOSTIC_ARRAY,
        "per node, 1 Hz: rate, jitter, misses, latency, stale, rejected",
    ),
    Topic("clock", CLOCK, "simulation time in lock-step mode"),
    Topic(
        EPOCH_TOPIC,
        TIME,
        "ROS time of the drive's sample 0 (0 in lock-step): a stamp is epoch + k dt; latched",
    ),
)

TOPIC_BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}

#: JointState topics of the contract, in the order one sample flows through the loop (the order the
#: offline writer writes a sample's messages in).
JOINT_TOPICS: tuple[str, ...] = (
    "reference",
    "drive/state",
    "model/state",
    "model/command",
    "controller/compensation",
    "drive/command",
    "drive/friction",
)


class UnknownMessageTypeError(LookupError):
    """A message type whose rosidl package is not installed; the message is one line."""


def message_class(msgtype: str) -> Any:
    """The rosidl class of ``pkg/msg/Name`` (imports the package's ``msg`` module, not rclpy).

    Raises:
        UnknownMessageTypeError: The package or the message is not available in this installation.
    """
    pkg, _, name = msgtype.partition("/msg/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError, ValueError):
        msg = f"message type {msgtype!r} is not available in this installation"
        raise UnknownMessageTypeError(msg) from None


#: Contract topics published and subscribed at the root of the graph, never under a node's namespace.
ABSOLUTE_TOPICS = frozenset({"clock", "diagnostics"})


def topic_path(name: str) -> str:
    """The name a node uses for contract topic ``name``: ``/name`` for :data:`ABSOLUTE_TOPICS`, else relative."""
    return f"/{name}" if name in ABSOLUTE_TOPICS else name

"""Raw record types of a bag, below every storage reader: what a storage file yields (no rclpy).

The storage readers (:mod:`.storage_mcap`, :mod:`.storage_sqlite3`, :mod:`.reader`) return a
:class:`RawBag`; :mod:`.align` turns it into aligned arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rosbags.interfaces import Qos


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag.

    Attributes:
        name: Absolute topic name.
        msgtype: ``pkg/msg/Name``.
        count: Number of messages read.
        offered_qos: Offered QoS profiles as recorded (dicts, rosbag2 v9 form).
    """

    name: str
    msgtype: str
    count: int
    offered_qos: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class DiagnosticSample:
    """One DiagnosticStatus of a ``diagnostics`` message.

    Attributes:
        stamp_ns: Header stamp of the DiagnosticArray [ns].
        name: Status name (the node).
        level: 0 OK, 1 WARN, 2 ERROR, 3 STALE.
        message: Status text.
        values: Key/value pairs as published.
    """

    stamp_ns: int
    name: str
    level: int
    message: str
    values: dict[str, str]


@dataclass
class RawBag:
    """Messages as read from a storage, before alignment.

    Attributes:
        topics: Absolute topic name -> summary.
        messages: Absolute topic name -> ``[(log_time_ns, cdr_bytes)]`` in storage order.
        custom: The bag's custom_data (or its sidecar copy).
        storage: ``mcap`` or ``sqlite3``.
        truncated: True if the recording did not finish.
        note: Why it counts as truncated ("" if it does not).
    """

    topics: dict[str, TopicSummary]
    messages: dict[str, list[tuple[int, bytes]]]
    custom: dict[str, str]
    storage: str
    truncated: bool
    note: str = ""


def qos_dicts(qos: Sequence[Qos]) -> list[dict[str, Any]]:
    """Offered QoS profiles as rosbag2 version 9 dicts (the form :class:`TopicSummary` keeps)."""
    from rosbags.rosbag2.metadata import dump_qos_v9

    return [dict(d) for d in dump_qos_v9(list(qos))]


def parse_qos_text(text: str) -> list[dict[str, Any]]:
    """QoS dicts of an ``offered_qos_profiles`` YAML text; [] if empty or unparsable (it is informational)."""
    if not text:
        return []
    from rosbags.rosbag2.metadata import parse_qos

    try:
        return qos_dicts(parse_qos(text))
    except Exception:  # QoS is informational; a bad entry must not make the data unreadable
        return []

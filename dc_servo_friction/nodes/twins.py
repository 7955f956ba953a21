"""One system per domain and namespace for nodes started one by one: a node refuses to run next to a live namesake.

`dc-servo run` keeps two of its runs apart with a machine-wide domain lock (:mod:`dc_servo_friction.domainlock`);
nodes started by hand (``ros2 run``, ``ros2 launch``, scripts) have no such lock. Every node publishes its
status on ``/diagnostics`` under its fully qualified name, with an ``instance`` value unique to its process
(:func:`instance_id`). For its first :data:`WATCH_S` a node listens there: a status of its own name from
another, older instance (by the start time in ``instance``) is a second, live copy of this node in the same
domain and namespace, that is, another system: the younger copy, never the running one, logs one line naming
the domain, the namespace and the nodes there, and stops (exit 2,
:data:`dc_servo_friction.nodes.process.EXIT_CONFIG`). A node that was killed publishes nothing more, so a
restarted node is no twin.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from dc_servo_friction.contract import topic_path

#: How long [s] after its creation a node listens for a namesake (the issue's "within 10 s" with margin).
WATCH_S = 8.0
#: A node starts its work only after listening this long [s]: two default diagnostics periods plus
#: discovery, so that a second copy never publishes into a running system before it has heard of it.
LISTEN_S = 2.5
#: After hearing a twin, collect the other nodes' statuses this long [s] before the refusal names them.
GATHER_S = 1.2
#: Key of the diagnostics value that names the process.
INSTANCE_KEY = "instance"


def instance_id(started_s: float) -> str:
    """``host:pid@start`` of this process: unique in a ROS domain; ``start`` is its wall-clock start [s]."""
    return f"{socket.gethostname()}:{os.getpid()}@{started_s:.6f}"


def _order(instance: str) -> tuple[float, str]:
    """(start time, instance) of an :func:`instance_id`: the older copy sorts first (unparsable: oldest)."""
    try:
        return float(instance.rpartition("@")[2]), instance
    except ValueError:
        return -1.0, instance


class TwinWatch:
    """Listens on ``/diagnostics`` for :data:`WATCH_S` for a live namesake of ``node``.

    The subscription stays (a few status messages per second, ignored after the watch): entities are
    never destroyed from inside a callback, which the executors of this rclpy do not survive reliably.

    Attributes:
        instance: This process's :func:`instance_id` (published in the node's diagnostics).
        twin: The other instance once heard (the refusal follows :data:`GATHER_S` later), else None.
        refusal: The refusal line once given, else None.
    """

    def __init__(self, node: Node, on_twin: Callable[[str], None]) -> None:
        """Subscribe to ``/diagnostics``; ``on_twin`` gets the refusal line."""
        self.node = node
        self.instance = instance_id(time.time())
        self.twin: str | None = None
        self.refusal: str | None = None
        self._on_twin = on_twin
        self._name = node.get_fully_qualified_name()
        self._seen: set[str] = set()
        self._since = time.monotonic()
        self._twin_at = 0.0
        self._sub: Any = node.create_subscription(DiagnosticArray, topic_path("diagnostics"), self._on_status, 10)

    def listened_s(self) -> float:
        """Seconds since the watch began."""
        return time.monotonic() - self._since

    def poll(self) -> None:
        """Give the refusal once :data:`GATHER_S` have passed since the twin was heard (also called per status)."""
        if self.twin is not None and self.refusal is None and time.monotonic() - self._twin_at >= GATHER_S:
            self.refusal = self._line(self.twin)
            self._on_twin(self.refusal)

    def _on_status(self, msg: DiagnosticArray) -> None:
        if self.refusal is not None or (self.twin is None and self.listened_s() > WATCH_S):
            return
        for st in msg.status:
            self._seen.add(st.name)
            if st.name != self._name or self.twin is not None:
                continue
            other = next((kv.value for kv in st.values if kv.key == INSTANCE_KEY), "")
            if other and other != self.instance and _order(other) < _order(self.instance):
                # The other system's nodes publish their status within a diagnostics period: name them all.
                self.twin, self._twin_at = other, time.monotonic()
        self.poll()

    def _line(self, other: str) -> str:
        ns = self.node.get_namespace()
        in_graph = {f"{s.rstrip('/')}/{n}" for n, s in self.node.get_node_names_and_namespaces() if s == ns}
        seen = {name for name in self._seen if name.rpartition("/")[0] == ns.rstrip("/")}
        domain = self.node.context.get_domain_id()
        return (
            f"another dc_servo_friction system runs on ROS_DOMAIN_ID {domain}, namespace {ns}: "
            f"{self._name} is alive there (process {other}); nodes in the namespace: "
            f"{', '.join(sorted(in_graph | seen))}. "
            "Refused: choose another ROS_DOMAIN_ID or namespace (-r __ns:=/axis2)"
        )

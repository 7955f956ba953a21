"""Which named peers a node sees on a topic, from the ROS graph (node names, not subscriber counts).

The lock-step drive waits for its peers by name: a count of matched subscriptions cannot tell the
controller from a recorder, a probe or ``ros2 topic echo``, so a run started in any order could begin
before the node that answers (or records) sample 0 was there.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

from rclpy.node import Node

if TYPE_CHECKING:
    from dc_servo_friction.nodes.drive import DriveNode


def subscribed_nodes(node: Node, topic: str) -> set[str]:
    """Names of the nodes in ``node``'s namespace with a subscription on ``topic`` (relative to it)."""
    name = node.resolve_topic_name(topic)
    ns = node.get_namespace()
    return {i.node_name for i in node.get_subscriptions_info_by_topic(name) if i.node_namespace == ns}


def publishing_nodes(node: Node, topic: str) -> set[str]:
    """Names of the nodes in ``node``'s namespace with a publisher on ``topic`` (relative to it)."""
    name = node.resolve_topic_name(topic)
    ns = node.get_namespace()
    return {i.node_name for i in node.get_publishers_info_by_topic(name) if i.node_namespace == ns}


def missing(wanted: Iterable[str], present: set[str]) -> list[str]:
    """The names of ``wanted`` (in order) that are not ``present``."""
    return [n for n in wanted if n not in present]


def drive_waits_for(drive: DriveNode) -> list[str]:
    """What ``drive`` still waits for before its first sample (empty: ready)."""
    what = []
    want = drive.timing.drive_state_subscribers
    n_sub = drive.pub_state.get_subscription_count()
    if n_sub < want:
        what.append(f"drive/state subscribers {n_sub}/{want}")
    what += [w for w in drive.start_conditions() if not w.startswith("drive/state ")]
    if drive.lockstep:
        # By name: in lock-step every peer must see sample 0 (the recorder included).
        seen = subscribed_nodes(drive, "drive/state")
        absent = missing(drive.timing.peers, seen)
        what += [f"{name} (a drive/state subscriber)" for name in absent]
        if absent and seen:
            what.append(f"(drive/state subscribers seen: {', '.join(sorted(seen))})")
        if "controller" not in publishing_nodes(drive, "drive/command"):
            what.append("controller (a drive/command publisher)")
    elif drive.sub_cmd.get_publisher_count() < 1:
        what.append("a publisher on drive/command (the controller)")
    return what

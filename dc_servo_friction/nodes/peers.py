"""Which named peers a node sees on a topic, from the ROS graph (node names, not subscriber counts).

The lock-step drive waits for its peers by name: a count of matched subscriptions cannot tell the
controller from a recorder, a probe or ``ros2 topic echo``, so a run started in any order could begin
before the node that answers (or records) sample 0 was there.
"""

from __future__ import annotations

from collections.abc import Iterable

from rclpy.node import Node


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

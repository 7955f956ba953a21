"""Which named peers a node sees on a topic (node names, not subscriber counts), and the drive's wait for them.

The lock-step drive waits for its peers by name: a count of matched subscriptions cannot tell the
controller from a recorder, a probe or ``ros2 topic echo``, so a run started in any order could begin
before the node that answers (or records) sample 0 was there.
"""

from __future__ import annotations

import time
from collections.abc import Generator, Iterable
from typing import TYPE_CHECKING

from rclpy.node import Node

from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.core.timing import NS_PER_S
from dc_servo_friction.nodes.host import ONCE, Wait

if TYPE_CHECKING:
    from dc_servo_friction.nodes.drive import DriveNode
    from dc_servo_friction.nodes.process import StopFlag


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


def wait_for_peers(drive: DriveNode, stop: StopFlag) -> Generator[Wait, None, bool]:
    """The drive's loop until its peers are up (:func:`drive_waits_for`) and discovery settled.

    Returns False if they were not all up after ``timing.start_timeout`` (logged in one line) or on a stop.
    """
    last = 0
    give_up = time.monotonic_ns() + int(drive.timing.start_timeout * NS_PER_S)
    while not stop:
        what = drive_waits_for(drive)
        if not what:
            break
        if time.monotonic_ns() > give_up:
            drive.get_logger().error(
                f"cannot start: after timing.start_timeout = {drive.timing.start_timeout:g} s still waiting for "
                + "; ".join(what)
            )
            return False
        last = drive.wait_log(what, last)
        yield ONCE, 0.05
    if stop:
        return False
    drive.sources.publishers = drive.sub_cmd.get_publisher_count()
    end = time.monotonic_ns() + int(drive.timing.settle * NS_PER_S)
    while not stop and time.monotonic_ns() < end:
        yield ONCE, 0.02
    drive.get_logger().info(f"{DRIVE_STARTED} {drive.timing.mode} at {drive.config.control.rate_hz:g} Hz")
    return True

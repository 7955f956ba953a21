"""`dc-servo topics`: the topic contract, and the live topics with their types and measured rates.

Without ROS traffic (or with ``--contract``) it prints the contract of
:mod:`dc_servo_friction.contract`: name, type and what the fields mean. Otherwise it also joins the
graph of the current ``ROS_DOMAIN_ID`` for about ``--duration`` seconds, subscribes (best effort,
which matches every publisher) to each live topic and prints its type, publisher count and
measured rate.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

from dc_servo_friction.cli.common import CliError
from dc_servo_friction.cli.ros_session import ros_session
from dc_servo_friction.contract import TOPIC_BY_NAME, TOPICS, UnknownMessageTypeError, message_class


def contract_table() -> str:
    """The topic contract as a text table."""
    width = max(len(t.name) for t in TOPICS)
    twidth = max(len(t.type) for t in TOPICS)
    lines = ["contract (names relative to the node namespace):"]
    for t in TOPICS:
        lines.append(f"  {t.name:<{width}}  {t.type:<{twidth}}  {t.content}")
    return "\n".join(lines)


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo topics`."""
    parser.add_argument("--contract", action="store_true", help="print the contract only (no ROS)")
    parser.add_argument(
        "--duration", type=float, default=1.0, metavar="S", help="measure live rates over S seconds (default 1)"
    )


def _stamper(box: list[float]) -> Callable[[Any], None]:
    """Subscription callback that appends the arrival time [s, monotonic] of every message to ``box``."""

    def on_message(_msg: Any) -> None:
        box.append(time.monotonic())

    return on_message


def live_topics(duration_s: float) -> list[tuple[str, str, int, float]]:
    """``(name, type, publishers, rate_hz)`` of every live topic, rates measured over ``duration_s``."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    with ros_session("dc_servo_topics") as ros:
        node, executor, stop = ros.node, ros.executor, ros.stop
        # Discovery: spin until the topic list stops growing (at most half the measurement window).
        end = time.monotonic() + max(0.3, duration_s / 2)
        names: list[tuple[str, list[str]]] = []
        while not stop and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            names = node.get_topic_names_and_types()
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1000,
            reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE,
        )
        counts: dict[str, list[float]] = {}
        for name, types in names:
            if name in ("/rosout", "/parameter_events") or not types:
                continue
            box = counts.setdefault(name, [])
            try:
                cls: Any = message_class(types[0])
            except UnknownMessageTypeError:
                continue
            node.create_subscription(cls, name, _stamper(box), qos, raw=True)
        end = time.monotonic() + duration_s
        while not stop and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        out = []
        for name, types in names:
            if name not in counts:
                continue
            t = counts[name]
            rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 2 and t[-1] > t[0] else 0.0
            out.append((name, types[0], node.count_publishers(name), rate))
        return out


def run(args: argparse.Namespace) -> int:
    """Print the contract and, unless --contract, the live topics."""
    import math
    import os

    print(contract_table())
    if args.contract:
        return 0
    if not (args.duration > 0.0 and math.isfinite(args.duration)):
        raise CliError(f"--duration {args.duration!r}: expected a finite time > 0 s")
    live = live_topics(args.duration)
    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    if not live:
        print(f"live: no topics in ROS_DOMAIN_ID={domain} (is the system running?)")
        return 0
    width = max(len(n) for n, *_ in live)
    twidth = max(len(t) for _, t, *_ in live)
    print(f"live (ROS_DOMAIN_ID={domain}, rates over {args.duration:g} s):")
    for name, msgtype, pubs, rate in sorted(live):
        known = any(name.endswith("/" + c) for c in TOPIC_BY_NAME)
        mark = "" if known else "  (not in the contract)"
        print(f"  {name:<{width}}  {msgtype:<{twidth}}  {pubs} pub  {rate:9.1f} Hz{mark}")
    return 0

"""`dc-servo play BAG`: republish a bag's topics with their recorded timing (a small `ros2 bag play`).

Messages are published as recorded, serialised CDR (rclpy ``Publisher.publish(bytes)``), on their
recorded topic names, paced by their log times divided by ``--rate``: the receive times of a
recorder bag, the sample times of an offline bag. Each topic gets a publisher with the recorded
reliability and durability (reliable, volatile, depth 1000 if none were recorded). ``--wait``
gives subscribers that time to match before the first message (DDS discovery takes a moment and a
volatile topic does not keep messages for late joiners). SIGINT or SIGTERM stops it: exit 0.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from typing import Any

from dc_servo_friction.cli.analyze import BAG_HELP
from dc_servo_friction.cli.common import CliError
from dc_servo_friction.contract import UnknownMessageTypeError, message_class
from dc_servo_friction.rosenv import apply_network_defaults

#: History depth of every republished topic.
DEPTH = 1000


#: After every publisher has a subscriber (``--wait``), wait this long [s] before the first message: the
#: subscriber's side of the match may come later (a reliable volatile reader drops samples before it), and
#: 0.25 s lost the first 45 of 301 messages once on a loaded machine.
MATCH_SETTLE_S = 1.0
#: At the end, wait up to this long [s] per topic for every subscriber to acknowledge the last messages.
ACK_TIMEOUT_S = 2.0


def qos_for(offered: list[dict[str, Any]]) -> Any:
    """A publisher QoS from recorded offered profiles (rosbag2 v9 dicts)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(str(p.get("reliability", "reliable")) != "best_effort" for p in offered)
    transient = bool(offered) and all(str(p.get("durability", "")) == "transient_local" for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def _selected(names: list[str], wanted: list[str] | None) -> list[str]:
    if not wanted:
        return names
    want = {"/" + w.strip("/") for w in wanted}
    chosen = [n for n in names if n in want or any(n.endswith(w) for w in want)]
    missing = sorted(w for w in want if not any(n == w or n.endswith(w) for n in names))
    if missing:
        msg = f"--topics: not in the bag: {', '.join(missing)} (it has: {', '.join(names)})"
        raise CliError(msg)
    return chosen


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo play`."""
    parser.add_argument("bag", metavar="BAG", help=BAG_HELP)
    parser.add_argument("--rate", type=float, default=1.0, metavar="X", help="playback speed factor (default 1)")
    parser.add_argument("--loop", action="store_true", help="play again from the start until interrupted")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (e.g. drive/state clock)")
    parser.add_argument(
        "--wait", type=float, default=0.0, metavar="S", help="wait up to S s for a subscriber on every topic first"
    )
    parser.add_argument("--allow-truncated", action="store_true", help="play what an unfinished recording holds")
    parser.add_argument("--quiet", action="store_true", help="no summary line")


def run(args: argparse.Namespace) -> int:
    """Republish the bag; exit 0 at its end or on SIGINT/SIGTERM, 2 on bad input."""
    import math

    from dc_servo_friction.bag.errors import BagError
    from dc_servo_friction.bag.reader import read_messages

    if not (args.rate > 0.0 and math.isfinite(args.rate)):
        raise CliError(f"--rate {args.rate!r}: expected a finite factor > 0")
    if not (args.wait >= 0.0 and math.isfinite(args.wait)):
        raise CliError(f"--wait {args.wait!r}: expected a finite time >= 0 s")
    try:
        bag = read_messages(args.bag, allow_truncated=args.allow_truncated)
    except BagError as exc:
        raise CliError(str(exc)) from None
    names = _selected(sorted(bag.topics), args.topics)
    chosen = set(names)
    plan = [(log, topic, data) for log, topic, data in bag.messages if topic in chosen]
    if not plan:
        raise CliError(f"{args.bag}: no messages to play")
    try:
        classes = {n: message_class(bag.topics[n].msgtype) for n in names}
    except UnknownMessageTypeError as exc:
        raise CliError(str(exc)) from None

    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import try_shutdown

    stop: list[int] = []
    apply_network_defaults()
    rclpy.init(args=["dc-servo-play"], signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda signum, _f: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    published = 0
    try:
        node = rclpy.create_node("dc_servo_play")
        pubs = {n: node.create_publisher(classes[n], n, qos_for(bag.topics[n].offered_qos)) for n in names}
        deadline = time.monotonic() + args.wait
        while args.wait > 0 and not stop and time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in pubs.values()):
                # Matched on our side does not mean the subscriber has matched us yet (discovery is
                # not symmetric): give its side a moment, or the first messages never reach it.
                time.sleep(MATCH_SETTLE_S)
                break
            time.sleep(0.01)  # polling the graph (no executor runs in this process)
        if not args.quiet:
            matched = {n: p.get_subscription_count() for n, p in pubs.items()}
            print(
                f"dc-servo play: {len(plan)} messages at {args.rate:g}x; subscribers {matched}",
                file=sys.stderr,
                flush=True,
            )
        rounds = 0
        while not stop:
            t0_log = plan[0][0]
            t0 = time.monotonic()
            for log, topic, data in plan:
                due = t0 + (log - t0_log) * 1e-9 / args.rate
                while not stop:
                    left = due - time.monotonic()
                    if left <= 0:
                        break
                    time.sleep(min(left, 0.05))
                if stop:
                    break
                pubs[topic].publish(data)
                published += 1
            rounds += 1
            if not args.loop:
                break
        # The last messages may still be in flight (a reliable sample lost once is sent again): wait for
        # every subscriber's acknowledgement before the publishers go, or the bag's tail is lost.
        for pub in pubs.values():
            pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
        node.destroy_node()
    finally:
        try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    if not args.quiet:
        what = "interrupted" if stop else "done"
        print(f"dc-servo play: {what}: {published} messages on {len(names)} topics", file=sys.stderr)
    return 0

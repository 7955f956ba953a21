"""Bare rclpy ping-pong baselines: a 1 kHz JointState ping answered by a pong, two processes or two nodes in one.

``python benchmarks/pingpong.py --layout processes|composed --duration 10 [--rate-hz 1000]`` prints one JSON line:
round-trip percentiles and the share of pings answered within one period (the loop's "in time"). The
ping node publishes on absolute deadlines (as the drive does) under an EventsExecutor spun with
``spin_once(timeout)``; the pong answers in its callback. ``composed``: both nodes in this process
under one executor; ``processes``: the pong is a child process (``--pong``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.utilities import ok
from sensor_msgs.msg import JointState

from dc_servo_friction.nodes.messages import data_qos

#: The loop's own data QoS, so the baseline differs from the loop only in what the nodes compute.
QOS = data_qos()


def pong_node() -> Node:
    """A node that answers every ``ping`` on ``pong`` with the same stamp."""
    node = Node("pong")
    pub = node.create_publisher(JointState, "pong", QOS)
    node.create_subscription(JointState, "ping", pub.publish, QOS)
    return node


def run_pong() -> int:
    """The pong as a process of its own (until SIGTERM)."""
    rclpy.init()
    ex = EventsExecutor()
    ex.add_node(pong_node())
    try:
        while ok():
            ex.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    return 0


def run_ping(layout: str, duration_s: float, rate_hz: float) -> dict[str, object]:
    """Ping at ``rate_hz`` for ``duration_s``; return the round-trip statistics."""
    child = None
    if layout == "processes":
        child = subprocess.Popen([sys.executable, __file__, "--pong"], stdin=subprocess.DEVNULL)
    rclpy.init()
    ex = EventsExecutor()
    node = Node("ping")
    sent: dict[int, int] = {}
    rtt: list[int] = []
    def on_pong(m: JointState) -> None:
        rtt.append(time.monotonic_ns() - sent[m.header.stamp.nanosec])

    node.create_subscription(JointState, "pong", on_pong, QOS)
    pub = node.create_publisher(JointState, "ping", QOS)
    ex.add_node(node)
    if child is None:
        ex.add_node(pong_node())
    while pub.get_subscription_count() < 1:
        ex.spin_once(timeout_sec=0.05)
    ex.spin_once(timeout_sec=0.5)
    period = int(1e9 / rate_hz)
    n = int(duration_s * rate_hz)
    t0 = time.monotonic_ns() + 10_000_000
    cpu0 = time.process_time_ns()
    msg = JointState(name=["motor"], position=[0.0])
    in_time = 0
    for k in range(n):
        deadline = t0 + k * period
        while (rem := deadline - time.monotonic_ns()) > 0:
            ex.spin_once(timeout_sec=rem / 1e9)
        in_time += len(rtt) >= k  # the answer to ping k-1 arrived before this deadline
        msg.header.stamp.nanosec = k % 1_000_000_000
        sent[k] = time.monotonic_ns()
        pub.publish(msg)
    end = time.monotonic_ns() + 200_000_000
    while len(rtt) < n and time.monotonic_ns() < end:
        ex.spin_once(timeout_sec=0.01)
    cpu_us = (time.process_time_ns() - cpu0) / 1e3
    if child is not None:
        child.terminate()
        child.wait(timeout=10)
    a = np.asarray(rtt, dtype=float) / 1e3
    return {
        "layout": layout,
        "rate_hz": rate_hz,
        "pings": n,
        "answered": len(rtt),
        "in_time_fraction": round(in_time / n, 5) if n else None,
        "rtt_us": {q: round(float(np.percentile(a, int(q[1:]))), 1) for q in ("p50", "p99")} if a.size else {},
        "ping_process_cpu_us_per_ping": round(cpu_us / n, 1) if n else None,
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def main() -> int:
    """Parse the options; run the pong or the ping."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--layout", choices=("processes", "composed"), default="composed")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--pong", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.pong:
        return run_pong()
    print(json.dumps(run_ping(args.layout, args.duration, args.rate_hz)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

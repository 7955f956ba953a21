"""The bare rclpy baseline of the loop: a 1 kHz ping-pong of JointStates, two processes or two nodes in one.

    .venv/bin/python benchmarks/pingpong.py --layout processes --duration 20   # ping and pong, a process each
    .venv/bin/python benchmarks/pingpong.py --layout composed --duration 20    # both nodes, one process

The ping node does what the drive does, without the plant: at each deadline t0 + k dt (monotonic
clock) it publishes a JointState stamped k dt on ``ping``; between deadlines it spins its
EventsExecutor. The pong node answers each ping at once on ``pong`` with the same stamp (what the
controller does, without the control law). A reply is *in time* if it arrived before the next
deadline, as the drive counts its commands. Same QoS (the nodes' data QoS), same loopback profile
(the process is claimed as a node's) and same priority option as the nodes. Prints one JSON line:
the in-time fraction, the round trip p50/p99/max [ms], missed replies and the CPU of the processes.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from typing import Any

import numpy as np

NS = 1_000_000_000


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _self_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _fifo(priority: int) -> None:
    if priority > 0:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))


def _init() -> Any:
    from dc_servo_friction.rosenv import apply_network_defaults, claim_process

    claim_process()
    apply_network_defaults()
    import rclpy

    rclpy.init()
    return rclpy


def _pong_node() -> Any:
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from dc_servo_friction.nodes.messages import data_qos

    node = Node("pong")
    pub = node.create_publisher(JointState, "pong", data_qos())

    def answer(msg: JointState) -> None:
        out = JointState()
        out.header.stamp = msg.header.stamp
        out.effort = [1.0]
        pub.publish(out)

    node.create_subscription(JointState, "ping", answer, data_qos())
    return node


def pong(args: argparse.Namespace) -> int:
    """The pong process: answer until SIGINT/SIGTERM."""
    import signal

    from rclpy.experimental.events_executor import EventsExecutor

    rclpy = _init()
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    node = _pong_node()
    executor = EventsExecutor()
    executor.add_node(node)
    _fifo(args.rt_priority)
    while not stop:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def ping(args: argparse.Namespace) -> dict[str, Any]:
    """The ping side (and the pong node too, composed): the run and its figures."""
    from rclpy.experimental.events_executor import EventsExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from dc_servo_friction.nodes.messages import data_qos

    peer = None
    if args.layout == "processes":
        cmd = [sys.executable, __file__, "--role", "pong", "--rt-priority", str(args.rt_priority)]
        peer = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
    rclpy = _init()
    node = Node("ping")
    executor = EventsExecutor()
    executor.add_node(node)
    if args.layout == "composed":
        executor.add_node(_pong_node())
    pub = node.create_publisher(JointState, "ping", data_qos())
    dt_ns = round(NS / args.rate)
    n = round(args.duration * args.rate)
    sent = np.zeros(n, dtype=np.int64)
    got = np.full(n, -1, dtype=np.int64)

    def on_pong(msg: JointState) -> None:
        k = round((msg.header.stamp.sec * NS + msg.header.stamp.nanosec) / dt_ns)
        if 0 <= k < n and got[k] < 0:
            got[k] = time.monotonic_ns()

    node.create_subscription(JointState, "pong", on_pong, data_qos())
    _fifo(args.rt_priority)
    end = time.monotonic() + 30.0
    while pub.get_subscription_count() < 1 or node.count_publishers("pong") < 1:  # discovery
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > end:
            raise SystemExit("pingpong: no peer after 30 s")
    for _ in range(200):  # let the match settle on both sides
        executor.spin_once(timeout_sec=0.005)
    cpu0, child0 = _self_cpu_s(), _children_cpu_s()
    msg = JointState()
    t0 = time.monotonic_ns() + 10 * dt_ns
    busy_ns = 200_000
    for k in range(n):
        deadline = t0 + k * dt_ns
        while (rem := deadline - time.monotonic_ns()) > 0:
            executor.spin_once(timeout_sec=(rem - busy_ns) / NS if rem > busy_ns else 0.0)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * dt_ns, NS)
        sent[k] = time.monotonic_ns()
        pub.publish(msg)
    stop_at = time.monotonic_ns() + 100 * dt_ns
    while time.monotonic_ns() < stop_at:
        executor.spin_once(timeout_sec=0.001)
    wall = (time.monotonic_ns() - t0) / NS
    cpu = _self_cpu_s() - cpu0
    if peer is not None:
        peer.terminate()
        peer.wait(timeout=10)
        cpu += _children_cpu_s() - child0
    rtt = (got - sent)[got >= 0] / 1e6
    next_deadline = t0 + (np.arange(n, dtype=np.int64) + 1) * dt_ns
    in_time = int(np.sum((got >= 0) & (got < next_deadline)))
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown()
    return {
        "layout": args.layout,
        "rate_hz": args.rate,
        "duration_s": args.duration,
        "rt_priority": args.rt_priority,
        "in_time_fraction": in_time / n,
        "missed": int(np.sum(got < 0)),
        "rtt_p50_ms": float(np.percentile(rtt, 50)) if rtt.size else None,
        "rtt_p99_ms": float(np.percentile(rtt, 99)) if rtt.size else None,
        "rtt_max_ms": float(rtt.max()) if rtt.size else None,
        "cpu_cores": cpu / wall,
    }


def main() -> int:
    """Run one side (``--role pong``) or the whole baseline, and print its JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", choices=("processes", "composed"), default="processes")
    parser.add_argument("--duration", type=float, default=20.0, help="run [s]")
    parser.add_argument("--rate", type=float, default=1000.0, help="pings per second")
    parser.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of every thread (0: none)")
    parser.add_argument("--role", choices=("ping", "pong"), default="ping", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "pong":
        return pong(args)
    print(json.dumps(ping(args)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

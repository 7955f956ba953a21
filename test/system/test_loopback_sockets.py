"""With loopback discovery no socket of ours is bound beyond loopback, and we still meet the rmw's own.

The drive and the controller run in real time, started as `dc-servo run` starts them (loopback range,
nothing else set); every UDP socket that each of them holds (its descriptors, looked up in
``/proc/PID/net/udp``, what ``ss -lunp`` shows) is bound to 127.0.0.1. A plain rclpy subscriber that
uses rmw_fastrtps's own LOCALHOST participant, as ``ros2 topic echo`` does, receives their samples.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback, wait_until

from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.rosenv import LOOPBACK_MARK, ros_env
from dc_servo_friction.rosenv import private_domain_id as fresh_domain

#: The plain subscriber: rmw_fastrtps's LOCALHOST participant (no profile), counts drive/state until it
#: has 101 samples or 15 s have passed. A participant that joins later meets running ones only after
#: some seconds (measured here: 0.2-4.6 s against our nodes, 2.5 s against a plain publisher).
LISTENER = textwrap.dedent(
    """
    import time, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node("plain_listener")
    got = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(JointState, "drive/state", got.append, qos)
    end = time.monotonic() + 15.0
    while time.monotonic() < end and len(got) <= 100:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(len(got))
    """
)


def udp_addresses(pid: int) -> list[str]:
    """Local addresses (``ip:port``) of every UDP socket that process ``pid`` holds."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue  # closed meanwhile
        if target.startswith("socket:["):
            inodes.add(target[len("socket:[") : -1])
    found = []
    for table, family in (("udp", socket.AF_INET), ("udp6", socket.AF_INET6)):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] not in inodes:
                continue
            hex_ip, hex_port = fields[1].split(":")
            raw = bytes.fromhex(hex_ip)
            words = struct.unpack(f"<{len(raw) // 4}I", raw)  # the kernel prints 32-bit words, host order
            packed = struct.pack(f">{len(words)}I", *words)
            ip = socket.inet_ntop(family, packed)
            found.append(f"{ip}:{int(hex_port, 16)}")
    return found


def test_loopback_nodes_bind_no_socket_beyond_loopback_and_meet_the_rmws_localhost(tmp_path: Path) -> None:
    domain = fresh_domain()
    params = {
        "timing.mode": "realtime",
        "timing.drive_state_subscribers": 1,
        "control.rate_hz": 250.0,
        "reference.duration": 30.0,
        "compensation.mode": "none",
    }
    cluster = Cluster(domain, tmp_path)
    assert cluster.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert LOOPBACK_MARK not in cluster.env  # the nodes apply the profile themselves
    try:
        ctrl = cluster.start("controller", params)
        drive = cluster.start("drive", params)
        wait_until(lambda: DRIVE_STARTED in drive.stderr, 60.0, "the drive to start")
        listener = subprocess.run(
            [sys.executable, "-c", LISTENER],
            env=ros_env(domain_id=domain, force_localhost=True),
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        sockets = {p.name: udp_addresses(p.pid) for p in (ctrl, drive)}
        codes = cluster.stop_all()
    finally:
        cluster.stop_all()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    print(sockets)
    for name, addresses in sockets.items():
        assert len(addresses) >= 2, (name, addresses)  # discovery and data, at least
        beyond = [a for a in addresses if not ipaddress.ip_address(a.rsplit(":", 1)[0]).is_loopback]
        assert not beyond, (name, beyond)
    assert listener.returncode == 0, listener.stderr
    assert int(listener.stdout.split()[-1]) > 100, listener.stdout  # 250 Hz, after discovery

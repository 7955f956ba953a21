"""Nodes started by hand next to a running system of ours on one domain and namespace refuse (nodes.twins).

A real-time drive and controller run; a second drive and a second controller started on the same domain
(as by ``ros2 run`` in another terminal) each exit 2 with one line naming the domain, the namespace and
the nodes there, while the first system runs on (it never refuses: the younger copy does). A controller
started after the first one was killed (a restart) is no twin: it runs.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback, wait_until
from sensor_msgs.msg import JointState

from dc_servo_friction.nodes.twins import WATCH_S
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe

PARAMS = {
    "timing.mode": "realtime",
    "control.rate_hz": 250.0,
    "reference.duration": 60.0,
    "compensation.mode": "inverse_model",
}


def test_second_copies_refuse_and_a_restart_runs(tmp_path: Path) -> None:
    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain)
    commands = probe.record("drive/command", JointState)
    try:
        ctrl = cluster.start("controller", PARAMS)
        drive = cluster.start("drive", {**PARAMS, "timing.drive_state_subscribers": 1})
        probe.wait_for(lambda: len(commands) > 100, 60.0, "the first system to run")
        twins = [cluster.start("drive", PARAMS), cluster.start("controller", PARAMS)]
        for twin in twins:
            # The watch ends WATCH_S after the node is built: a refusal comes before it or never.
            wait_until(lambda t=twin: t.poll() is not None, 30.0 + WATCH_S, f"the second {twin.name} to refuse")
            assert twin.returncode == 2, twin.stderr[-2000:]
            lines = [ln for ln in twin.stderr.splitlines() if "another dc_servo_friction system" in ln]
            assert len(lines) == 1, twin.stderr[-2000:]
            assert re.search(rf"ROS_DOMAIN_ID {domain}, namespace /: /{twin.name} is alive", lines[0]), lines[0]
            assert "/controller" in lines[0] and "/drive" in lines[0], lines[0]
        assert drive.poll() is None and ctrl.poll() is None
        n = len(commands)
        probe.wait_for(lambda: len(commands) > n + 100, 30.0, "the first system to run on")
        # A restart: the killed controller publishes no diagnostics any more, so the new one runs.
        safe_before = drive.stderr.count("SAFE STATE")
        ctrl.kill()
        probe.wait_for(lambda: drive.stderr.count("SAFE STATE") > safe_before, 10.0, "the drive's safe state")
        again = cluster.start("controller", PARAMS)
        probe.wait_for(lambda: "fresh commands" in drive.stderr.split("SAFE STATE")[-1], 60.0, "fresh commands")
        # It answers (fresh commands above) only after LISTEN_S of listening heard no live namesake.
        assert again.poll() is None, again.stderr[-2000:]
        assert "another dc_servo_friction system" not in again.stderr
    finally:
        probe.close()
        codes = cluster.stop_all()
    survivors = {k: v for k, v in codes.items() if not k.startswith(("drive#2", "controller#3", "controller#0"))}
    assert all(rc == 0 for rc in survivors.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))

"""Runtime sets pass the start-up checks: a refused set leaves the node running, its output finite."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe

PARAMS = {"timing.mode": "realtime", "control.rate_hz": 200.0, "timing.command_timeout": 0.5}


def test_refused_runtime_sets_leave_drive_and_controller_running_and_finite(tmp_path: Path) -> None:
    from rclpy.parameter_client import AsyncParameterClient

    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain)
    states = probe.record("drive/state", JointState)
    commands = probe.record("drive/command", JointState)
    try:
        ctrl = cluster.start("controller", PARAMS)
        drive = cluster.start("drive", PARAMS)
        clients = {name: AsyncParameterClient(probe.node, name) for name in ("controller", "drive")}
        for client in clients.values():
            probe.wait_for(client.services_are_ready, 60.0, "the parameter services")
        probe.wait_for(lambda: len(commands) > 20, 60.0, "the loop to run")

        def set_(node: str, param: Parameter) -> object:
            future = clients[node].set_parameters_atomically([param])
            probe.wait_for(future.done, 60.0, "a parameter service reply")
            return future.result().result  # type: ignore[union-attr]

        slow = set_("controller", Parameter("drive.J", value=1000.0))  # the margins leave no positive gain
        assert not slow.successful and "Kp" in slow.reason, slow.reason
        huge = set_("drive", Parameter("drive.R_A", value=1e300))  # a non-finite discretised plant
        assert not huge.successful and "non-finite" in huge.reason and "R_A" in huge.reason, huge.reason
        n = len(states)
        probe.wait_for(lambda: len(states) > n + 50, 30.0, "drive states after the refused sets")
        assert ctrl.poll() is None and drive.poll() is None
        codes = cluster.stop_all()
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert all(rc == 0 for rc in codes.values()), codes
    assert all(math.isfinite(v) for m in states for v in (*m.position, *m.velocity, *m.effort))
    assert all(math.isfinite(m.effort[0]) for m in commands)
    assert no_traceback(*(p.stderr for p in cluster.procs))

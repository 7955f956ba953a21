"""Diagnostics of two axes in two namespaces aggregate on the one absolute ``/diagnostics`` topic."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from nodes_support import Cluster, no_traceback

from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe

AXES = ("/axis1", "/axis2")
PARAMS = {
    "timing.mode": "realtime",
    "control.rate_hz": 200.0,
    "timing.diagnostics_period": 0.3,
    "timing.command_timeout": 0.5,
}


def test_two_namespaced_axes_report_on_one_diagnostics_topic(tmp_path: Path) -> None:
    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain)
    seen: dict[str, int] = {}

    def on_diagnostics(arr: DiagnosticArray) -> None:
        for status in arr.status:
            seen[status.name] = seen.get(status.name, 0) + 1

    probe.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 100)
    namespaced = {ns: probe.record(f"{ns}/diagnostics", DiagnosticArray) for ns in AXES}
    want = {f"{ns}/{node}" for ns in AXES for node in ("drive", "controller")}
    try:
        for ns in AXES:
            for exe in ("controller", "drive"):
                cluster.start(exe, PARAMS, extra=["-r", f"__ns:={ns}"])
        probe.wait_for(lambda: want <= set(seen), 60.0, f"diagnostics statuses {sorted(want)} on /diagnostics")
        probe.spin_for(0.5)
        codes = cluster.stop_all()
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    assert want <= set(seen), seen
    assert all(not msgs for msgs in namespaced.values()), "diagnostics published under a namespace"

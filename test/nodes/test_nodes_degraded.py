"""Commands that keep arriving late: the real-time drive applies 0 V (DEGRADED) and says so, then resumes.

A probe plays the controller. It answers every drive sample k with the stamp of sample k-1, so each command
arrives a period late: to the loop, extra delay (core.lateness). Below ``timing.min_in_time`` in time over the
last second the drive must apply 0 V, log one DEGRADED line with the remedies and report ERROR; once the probe
answers each sample in time again and the last second is RESUME_MARGIN above the threshold, the commands apply
again. The voltage the drive applied is read from its own drive/state (second effort entry).
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from nodes_support import Cluster, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe

RATE_HZ = 250.0
VOLTAGE_V = 1.5
PARAMS = {
    "timing.mode": "realtime",
    "control.rate_hz": RATE_HZ,
    "timing.command_timeout": 1.0,  # a late command is held, never stale: only the in-time fraction acts
    "timing.min_in_time": 0.9,
    "timing.drive_state_subscribers": 1,
    "reference.duration": 60.0,
}


def test_late_commands_degrade_the_drive_to_0_v_and_in_time_ones_bring_it_back(tmp_path: Path) -> None:
    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain, rt_priority=5)
    states = probe.record("drive/state", JointState)
    probe.record("diagnostics", DiagnosticArray)
    pub = probe.publisher("drive/command", JointState)
    try:
        drive = cluster.start("drive", PARAMS)
        answered = 0

        def answer(late: bool, until: object) -> None:
            """Answer every new drive sample (one period late if ``late``) until ``until()`` holds."""
            nonlocal answered
            end = 0
            while not until():
                probe.spin_for(0.001)
                for m in states[answered:]:
                    prev = states[max(answered - 1, 0)] if late else m
                    cmd = JointState()
                    cmd.name = ["motor"]
                    cmd.header.stamp = prev.header.stamp
                    cmd.effort = [VOLTAGE_V]
                    pub.publish(cmd)
                    answered += 1
                end += 1
                assert end < 20_000, "the drive did not change its state in time"

        answer(late=True, until=lambda: "DEGRADED at sample" in drive.stderr)
        line = next(ln for ln in drive.stderr.splitlines() if "DEGRADED at sample" in ln)
        assert "below timing.min_in_time = 0.9: 0 V until 95 %" in line, line
        assert "try the composed layout" in line, line
        degraded_from = len(states)
        answer(late=True, until=lambda: len(states) > degraded_from + 50)
        applied = [m.effort[1] for m in states[degraded_from + 5 : degraded_from + 50]]
        assert applied and all(v == 0.0 for v in applied), applied[:10]
        said = lambda: any(d.get("degraded") == "true" for d in probe.diagnostics_of("drive"))  # noqa: E731
        probe.wait_for(said, 10.0, "degraded diagnostics")
        degraded = next(d for d in probe.diagnostics_of("drive") if d.get("degraded") == "true")
        assert degraded["_level"] == "2", degraded
        answer(late=False, until=lambda: "leaving the degraded state" in drive.stderr)
        back_from = len(states)
        answer(late=False, until=lambda: len(states) > back_from + 30)
        applied = [m.effort[1] for m in states[back_from + 5 : back_from + 30]]
        assert applied and all(v == VOLTAGE_V for v in applied), applied[:10]
    finally:
        codes = cluster.stop_all()
        probe.close()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(drive.stderr)
    report = drive.timing_report()
    assert report["counters"]["degraded_ticks"] > 50, report["counters"]

"""Real time at 1 kHz under a CPU hog: the loop keeps running, misses are counted, nothing breaks.

The four loop nodes run in real time at the default 1 kHz with ordinary scheduling (no real-time
priority: the worst case a user meets), while a bounded busy loop started by this test occupies a core.
Expected: the reference runs to its end; every node exits 0 on SIGINT without a traceback; the drive's
shutdown report accounts for every tick (in time + late + safe + start + blocked = ticks) and its
deadline misses equal late + safe ticks, so misses are counted rather than lost; the drive's state stays
finite and within its own limits (|i_A| <= current limit, |omega| <= the no-load speed at the voltage
limit, |u_A| <= voltage limit), and the position never swings past twice the reference amplitude: with
ordinary scheduling and a hog, 5-50 % of commands arrive in time here, and below timing.min_in_time the
drive applies 0 V and says so (DEGRADED, core.lateness) instead of running a loop whose held late commands
act as extra delay (before, it swung to ~0.7 rad; docs/timing.md). The in-time fraction is a benchmark
figure (benchmarks/run_all.py).
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe

DURATION_S = 3.0
AMPLITUDE_RAD = 1.0e-2
VOLTAGE_LIMIT_V = 24.0
CURRENT_LIMIT_A = 5.0
K_PHI = 0.1


def test_realtime_loop_survives_a_cpu_hog(tmp_path: Path) -> None:
    domain = fresh_domain()
    params = {
        "timing.mode": "realtime",
        "timing.wait_subscribers": 0,  # no recorder here: only the drive waits for its 4 readers
        "reference.duration": DURATION_S,
        "reference.amplitude": AMPLITUDE_RAD,
    }
    # Bounded: it ends by itself after 60 s even if this test dies; killed below by its PID.
    hog = subprocess.Popen(
        [sys.executable, "-c", "import time\nend = time.monotonic() + 60\nwhile time.monotonic() < end:\n    pass"]
    )
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain)
    states = probe.record("drive/state", JointState)
    try:
        ref = cluster.start("reference", params)
        cluster.start("model", params)
        cluster.start("controller", params)
        drive = cluster.start("drive", {**params, "timing.drive_state_subscribers": 4})
        probe.wait_for(lambda: ref.proc.poll() is not None, 90.0, "the reference to finish under load")
        assert ref.proc.returncode == 0, ref.stderr
        probe.spin_for(0.2)
    finally:
        hog.kill()
        hog.wait(timeout=10)
        codes = cluster.stop_all()
        probe.close()
    assert all(code == 0 for code in codes.values()), codes
    for p in cluster.procs:
        assert no_traceback(p.stdout, p.stderr), f"{p.name}:\n{p.stderr[-3000:]}"
    report = drive.timing_report()
    counters = report["counters"]
    ticks = {k: int(v) for k, v in counters.items() if k.startswith("ticks_")}
    assert sum(ticks.values()) == int(report["samples"]), (ticks, report["samples"])
    assert int(counters["deadline_misses"]) == ticks.get("ticks_late", 0) + ticks.get("ticks_safe", 0), counters
    # The loop kept running: the drive advanced over most of the run (it skips and counts periods it
    # was descheduled for; a 2-core machine with a hog on one core still gives it the other).
    assert int(report["samples"]) >= 0.5 * DURATION_S * 1000.0, report
    assert states, "no drive/state received"
    samples = [(m.position[0], m.velocity[0], m.effort[0]) for m in states]
    assert all(math.isfinite(v) for s in samples for v in s)
    # Bounded by the drive's own limits: current limit, and the no-load speed at the voltage limit.
    assert max(abs(s[2]) for s in samples) <= CURRENT_LIMIT_A + 1e-9
    assert max(abs(s[1]) for s in samples) <= 1.05 * VOLTAGE_LIMIT_V / K_PHI
    assert abs(float(report["applied_voltage_v"])) <= VOLTAGE_LIMIT_V
    theta_max = max(abs(s[0]) for s in samples)
    in_time = ticks.get("ticks_in_time", 0) / max(1, int(report["samples"]))
    print(f"under a CPU hog: {in_time:.0%} of commands in time, max |theta| = {theta_max:.3g} rad")
    # Held late commands act as extra delay: below timing.min_in_time the drive applies 0 V and says so
    # (core.lateness), so the position never swings past the reference (before, to ~0.7 rad here).
    if in_time < 0.5:
        assert "DEGRADED at sample" in drive.stderr, drive.stderr[-3000:]
    assert theta_max <= 2.0 * AMPLITUDE_RAD, f"max |theta| {theta_max:.3g} rad at {in_time:.0%} of commands in time"

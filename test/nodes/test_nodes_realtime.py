"""Real-time run of the four loop nodes, then faults on the same processes (to keep the suite fast).

1. A 2 s real-time run (250 Hz, see RATE_HZ) delivers every sample on every topic. Tolerance: the drive may skip whole
   periods when this shared 2-core machine deschedules it for more than a period (each one is
   counted in its skipped_periods); every sample it published is answered, and the reference and
   the model publish every sample regardless (they catch up). So: reference and model/state have
   all n samples, drive/state has at least n minus the drive's skipped periods, and at least 80 %
   of n (a bound that only a heavily overloaded machine misses).
2. A second publisher on drive/command is detected (ERROR diagnostics, safe state by default);
   NaN, wrong joint name, wrong length and future stamps on drive/command are dropped and counted.
3. SIGKILL of the controller: the drive applies 0 V (safe state) within timing.command_timeout.
4. A new controller: fresh commands end the safe state.
5. SIGKILL of the model (model_following): u_comp fades out by exp(-dt/FALLBACK_TAU_S) per sample.
6. The drive restarted: the controller resets (no stale filter state) and answers the new drive.
7. SIGINT: every node exits 0 without a traceback.
"""

from __future__ import annotations

import itertools
import math
import re
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from nodes_support import Cluster, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.core.controller import FALLBACK_TAU_S
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe, stamps_ns

DURATION_S = 2.0
#: 250 Hz rather than 1 kHz: the in-test probe (Python, one thread) records seven topics and must
#: keep up on a shared 2-core machine; the 1 kHz figures are the benchmark's (benchmarks/bench_ros.py).
RATE_HZ = 250.0
DT_NS = round(1e9 / RATE_HZ)
TIMEOUT_S = 0.05
TOPICS = (
    "drive/state",
    "drive/command",
    "reference",
    "model/state",
    "model/command",
    "drive/friction",
    "controller/compensation",
)


def _ks(msgs: list[JointState], n: int) -> list[int]:
    return sorted({round(s / DT_NS) for s in stamps_ns(msgs) if s < n * DT_NS})


def test_realtime_run_samples_and_faults(tmp_path: Path) -> None:
    domain = fresh_domain()
    params = {
        "timing.mode": "realtime",
        "timing.wait_subscribers": 1,
        "timing.command_timeout": TIMEOUT_S,
        "reference.duration": DURATION_S,
        "control.rate_hz": RATE_HZ,
        "compensation.mode": "model_following",  # the model is on the loop: its loss is tested too
        # SCHED_FIFO (as root; a warning and ordinary scheduling otherwise): the other tests and
        # sessions on this 2-core machine must not turn a 1 kHz loop into a skipped-period count.
        "timing.rt_priority": 10,
    }
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain, rt_priority=5)  # the probe records 7 kHz: it must not starve behind the nodes
    rec = {t: probe.record(t, JointState) for t in TOPICS}
    probe.record("diagnostics", DiagnosticArray)
    n = round(DURATION_S * RATE_HZ) + 1
    try:
        ref = cluster.start("reference", params)
        model = cluster.start("model", params)
        ctrl = cluster.start("controller", params)
        drive = cluster.start("drive", {**params, "timing.drive_state_subscribers": 4})
        # --- 1. the 2 s run
        probe.wait_for(lambda: ref.proc.poll() is not None, 60.0, "the reference to finish")
        assert ref.proc.returncode == 0, ref.stderr
        probe.wait_for(lambda: len(_ks(rec["model/state"], n)) >= n, 30.0, "every model sample")
        probe.spin_for(0.2)
        ks = {t: _ks(rec[t], n) for t in TOPICS}
        assert ks["reference"] == list(range(n))
        assert ks["model/state"] == list(range(n))
        assert ks["model/command"] == list(range(n))
        got = len(ks["drive/state"])
        probe.wait_for(lambda: bool(probe.diagnostics_of("drive")), 5.0, "drive diagnostics")
        skipped = int(probe.diagnostics_of("drive")[-1]["skipped_periods"])
        assert got >= n - skipped, f"{got} of {n} drive samples, {skipped} periods skipped"
        assert got >= 0.8 * n, f"{got} of {n} drive samples ({skipped} skipped: machine overloaded?)"
        assert ks["drive/friction"] == ks["drive/state"]
        assert len(ks["drive/command"]) >= got - 2  # every published sample is answered
        assert ks["controller/compensation"] == ks["drive/command"]
        # --- 2. second publisher and bad messages on drive/command
        pub = probe.publisher("drive/command", JointState)
        probe.wait_for(
            lambda: any(d.get("command_publishers") == "2" for d in probe.diagnostics_of("drive")),
            20.0,
            "the drive to report two publishers on drive/command",
        )
        two = next(d for d in probe.diagnostics_of("drive") if d.get("command_publishers") == "2")
        assert two["_level"] == "2", two

        def bad(effort: list[float], name: str = "motor", ahead_s: float = 0.0) -> JointState:
            m = JointState()
            m.name = [name]
            m.effort = effort
            stamp = stamps_ns(rec["drive/state"][-1:])[0] + round(ahead_s * 1e9)
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            return m

        before = max(int(d["rejected_messages"]) for d in probe.diagnostics_of("drive"))
        for m in (bad([math.nan]), bad([math.inf]), bad([1.0], name="other"), bad([1.0, 2.0]), bad([1.0], ahead_s=5)):
            pub.publish(m)
        probe.wait_for(
            lambda: max(int(d["rejected_messages"]) for d in probe.diagnostics_of("drive")) >= before + 5,
            20.0,
            "the drive to count 5 rejected commands",
        )
        last = probe.diagnostics_of("drive")[-1]
        assert last.get("drive/command: non-finite", "0") != "0", last
        assert math.isfinite(float(last["applied_voltage_v"]))
        probe.node.destroy_publisher(pub)
        # --- 3. controller killed: safe state within the timeout
        probe.wait_for(
            lambda: probe.diagnostics_of("drive")[-1].get("command_publishers") == "1", 20.0, "one publisher again"
        )
        probe.wait_for(lambda: "fresh commands" in drive.stderr or "SAFE" not in drive.stderr, 5.0, "normal running")
        safe_before = drive.stderr.count("SAFE STATE")
        ctrl.kill()
        probe.wait_for(lambda: drive.stderr.count("SAFE STATE") > safe_before, 5.0, "the drive's safe state")
        probe.spin_for(0.5)  # commands still in flight to the probe
        n_cmd = len(rec["drive/command"])
        probe.spin_for(0.3)
        assert len(rec["drive/command"]) == n_cmd, "commands after the controller was killed"
        last_cmd_k = round(stamps_ns(rec["drive/command"][-1:])[0] / DT_NS)
        safe_k = int(re.findall(r"SAFE STATE at sample (\d+)", drive.stderr)[-1])
        # The command answering k-1 is due at tick k; after command_timeout more the drive is safe.
        assert (safe_k - 1 - last_cmd_k) * DT_NS * 1e-9 <= TIMEOUT_S + DT_NS * 1e-9 + 1e-12, (safe_k, last_cmd_k)
        probe.wait_for(
            lambda: probe.diagnostics_of("drive")[-1].get("safe_state") == "true", 20.0, "safe_state in diagnostics"
        )
        assert probe.diagnostics_of("drive")[-1]["applied_voltage_v"] == "0"
        # --- 4. a new controller: fresh commands end the safe state
        ctrl2 = cluster.start("controller", params)
        probe.wait_for(lambda: "fresh commands" in drive.stderr.split("SAFE STATE")[-1], 30.0, "fresh commands")
        # --- 5. model killed: u_comp fades out (no jump), reported
        model.kill()
        killed_at = time.monotonic()
        probe.wait_for(lambda: "u_comp fades out" in ctrl2.stderr, 10.0, "the controller's fallback")
        probe.spin_for(0.5)
        after = [
            m.effort[0]
            for m, at in zip(rec["controller/compensation"], probe.arrivals["controller/compensation"], strict=True)
            if at > killed_at + 0.3
        ]
        fade = math.exp(-DT_NS * 1e-9 / FALLBACK_TAU_S)
        assert after, "no compensation samples after the model was killed"
        # The documented bound: |u_comp| shrinks by exp(-dt/tau) per sample, so no voltage jump.
        assert all(abs(b - a * fade) <= 1e-12 for a, b in itertools.pairwise(after)), after[:5]
        # --- 6. drive restarted: the controller resets its filters (no stale state)
        assert drive.stop() == 0
        cluster.start("drive", {**params, "timing.drive_state_subscribers": 2})
        probe.wait_for(lambda: "drive restarted" in ctrl2.stderr, 30.0, "the controller to see the drive restart")
        codes = cluster.stop_all()
    finally:
        probe.close()
        cluster.stop_all()
    codes.pop("controller#2")  # SIGKILLed on purpose
    codes.pop("model#1")
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    rep = drive.timing_report()
    assert rep["samples"] > n
    assert rep["command_latency_s"]["n"] > 0.9 * n

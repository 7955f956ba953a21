"""Real time agrees with the offline fault injection: a controller stalled 2 s (SIGSTOP) resumes bumplessly.

The drive and the controller run in real time (inverse_model, u_hat_source = command: the source
that wound up to 24 V before the drive reported its applied voltage). The controller is stopped with
SIGSTOP for 2 s and continued; the drive goes to 0 V after timing.command_timeout and leaves the safe
state on fresh commands. Over the second after that, the voltage the drive applied (the second
effort entry of drive/state) stays within what the friction and the reference need.
"""

from __future__ import annotations

import re
import signal
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, Probe, fresh_domain, no_traceback, stamps_ns
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import sample

RATE_HZ = 1000.0
STALL_S = 2.0


def test_sigstop_of_the_controller_resumes_without_a_voltage_kick(tmp_path: Path) -> None:
    domain = fresh_domain()
    params = {
        "timing.mode": "realtime",
        "timing.command_timeout": 0.05,
        "timing.drive_state_subscribers": 2,
        "reference.duration": 8.0,
        "control.rate_hz": RATE_HZ,
        "compensation.mode": "inverse_model",
        "compensation.u_hat_source": "command",
        "timing.rt_priority": 10,
    }
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain, rt_priority=5)
    states = probe.record("drive/state", JointState)
    try:
        ctrl = cluster.start("controller", params)
        drive = cluster.start("drive", params)
        probe.wait_for(lambda: DRIVE_STARTED in drive.stderr, 60.0, "the drive to start")
        probe.spin_for(2.3)
        ctrl.proc.send_signal(signal.SIGSTOP)
        try:
            probe.spin_for(STALL_S)
        finally:
            ctrl.proc.send_signal(signal.SIGCONT)
        probe.wait_for(lambda: "fresh commands" in drive.stderr, 10.0, "fresh commands after the stall")
        probe.spin_for(2.0)
        codes = cluster.stop_all()
    finally:
        probe.close()
        cluster.stop_all()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    safe_k = int(re.findall(r"SAFE STATE at sample (\d+)", drive.stderr)[0])
    back_k = int(re.findall(r"fresh commands at sample (\d+)", drive.stderr)[0])
    assert (back_k - safe_k) / RATE_HZ > 0.5 * STALL_S, (safe_k, back_k)
    assert "resumed at sample" in ctrl.stderr  # the controller saw the gap and restarted its filters
    cfg = Config.from_values({k: v for k, v in params.items() if not k.startswith("timing.")})
    ref = sample(cfg.reference, cfg.friction.vs, cfg.control.dt_s).position
    dt_ns = round(1e9 / RATE_HZ)
    ks = np.array([round(s / dt_ns) for s in stamps_ns(states)])
    theta = np.array([m.position[0] for m in states])
    applied = np.array([m.effort[1] for m in states])  # applied over the period ending at the sample
    inside = ks < ref.size
    ks, theta, applied = ks[inside], theta[inside], applied[inside]
    err = np.abs(ref[ks] - theta)
    after = (ks > back_k) & (ks <= back_k + round(RATE_HZ))
    assert after.sum() > 0.5 * RATE_HZ  # the in-test probe may miss samples under load
    end_err = float(err[ks <= back_k][-1])
    assert float(np.max(np.abs(applied[after]))) <= 3.0, float(np.max(np.abs(applied[after])))
    print(
        f"after the stall: max |u| {np.max(np.abs(applied[after])):.3f} V, max |e| {np.max(err[after]):.4g} rad, "
        f"|e| at the end of the stall {end_err:.4g} rad"
    )
    assert float(np.max(err[after])) <= 1.1 * end_err, (float(np.max(err[after])), end_err)
    during = (ks > safe_k + 1) & (ks <= back_k)
    assert np.all(applied[during] == 0.0)  # the safe state really held 0 V

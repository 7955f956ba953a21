"""Faults on a real-time drive and controller: real time agrees with the offline fault injection.

1. SIGSTOP of the controller for 2 s (inverse_model, u_hat_source = command: the source that wound
   up to 24 V before the drive reported its applied voltage): the drive goes to 0 V after
   timing.command_timeout and leaves the safe state on fresh commands; over the second after that,
   the voltage the drive applied (the second effort entry of drive/state) stays within what the
   friction and the reference need, and the error within 10 % of the stall's own.
2. A rogue 24 V publisher on drive/command (the in-test probe answers every drive/state sample it
   sees, as a second controller would, for 1 s, then leaves): the drive holds 0 V
   (timing.multiple_publishers = safe_state) from the tick after its publisher matched (at most
   two periods after its first answer) until it left; at most 2 periods of its commands are applied.
"""

from __future__ import annotations

import re
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import sample
from dc_servo_friction.nodes.messages import data_qos
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe

STALL_S = 2.0
ROGUE_V = 24.0


def realtime_params(rate_hz: float, **extra: Any) -> dict[str, Any]:
    """A real-time drive and controller (and the probe on drive/state) at ``rate_hz``, SCHED_FIFO."""
    return {
        "timing.mode": "realtime",
        "timing.command_timeout": 0.05,
        "timing.drive_state_subscribers": 2,
        "control.rate_hz": rate_hz,
        "timing.rt_priority": 10,
        **extra,
    }


def test_sigstop_of_the_controller_resumes_without_a_voltage_kick(tmp_path: Path) -> None:
    domain = fresh_domain()
    rate_hz = 1000.0  # the defaults: inverse_model's Q filter is tuned for 1 kHz
    params = realtime_params(
        rate_hz,
        **{"reference.duration": 8.0, "compensation.mode": "inverse_model", "compensation.u_hat_source": "command"},
    )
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
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    # The stall is the longest safe period (a loaded machine may add short ones of its own).
    safes = [int(k) for k in re.findall(r"SAFE STATE at sample (\d+)", drive.stderr)]
    backs = [int(k) for k in re.findall(r"fresh commands at sample (\d+)", drive.stderr)]
    safe_k, back_k = max(zip(safes, backs, strict=False), key=lambda p: p[1] - p[0])
    assert (back_k - safe_k) / rate_hz > 0.5 * STALL_S, (safe_k, back_k)
    assert "resumed at sample" in ctrl.stderr  # the controller saw the gap and restarted its filters
    cfg = Config.from_values({k: v for k, v in params.items() if not k.startswith("timing.")})
    ref = sample(cfg.reference, cfg.friction.vs, cfg.control.dt_s).position
    dt_ns = round(1e9 / rate_hz)
    ks = np.array([round(s / dt_ns) for s in probe.sample_stamps(states)])
    theta = np.array([m.position[0] for m in states])
    applied = np.array([m.effort[1] for m in states])  # applied over the period ending at the sample
    inside = ks < ref.size
    ks, theta, applied = ks[inside], theta[inside], applied[inside]
    err = np.abs(ref[ks] - theta)
    after = (ks > back_k) & (ks <= back_k + round(rate_hz))
    assert after.sum() > 0.5 * rate_hz  # the in-test probe may miss samples under load
    end_err = float(err[ks <= back_k][-1])
    assert float(np.max(np.abs(applied[after]))) <= 3.0, float(np.max(np.abs(applied[after])))
    print(
        f"after the stall: max |u| {np.max(np.abs(applied[after])):.3f} V, max |e| {np.max(err[after]):.4g} rad, "
        f"|e| at the end of the stall {end_err:.4g} rad"
    )
    assert float(np.max(err[after])) <= 1.1 * end_err, (float(np.max(err[after])), end_err)
    during = (ks > safe_k + 1) & (ks <= back_k)
    assert np.all(applied[during] == 0.0)  # the safe state really held 0 V


def test_a_rogue_publisher_is_never_applied_for_more_than_two_periods(tmp_path: Path) -> None:
    domain = fresh_domain()
    rate_hz = 250.0  # the probe answers in Python: it cannot keep up with 1 kHz on this machine
    # P only: inverse_model's default Q filter (tau_q = 0.5 ms) is tuned for 1 kHz and oscillates
    # at 250 Hz (offline too).
    params = realtime_params(rate_hz, **{"reference.duration": 6.0, "compensation.mode": "none"})
    dt_ns = round(1e9 / rate_hz)
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain, rt_priority=5)
    states = probe.record("drive/state", JointState)
    rogue: list[object] = []  # the publisher while the rogue is on
    answered: list[int] = []

    def answer(msg: JointState) -> None:
        if rogue:
            cmd = JointState()
            cmd.header.stamp = msg.header.stamp
            cmd.name = ["motor"]
            cmd.effort = [ROGUE_V]
            rogue[0].publish(cmd)  # type: ignore[attr-defined]
            answered.append(round(probe.sample_stamps([msg])[0] / dt_ns))

    probe.node.create_subscription(JointState, "drive/state", answer, data_qos())
    try:
        cluster.start("controller", params)
        drive = cluster.start("drive", params)
        probe.wait_for(lambda: DRIVE_STARTED in drive.stderr, 60.0, "the drive to start")
        probe.spin_for(1.0)
        rogue.append(probe.node.create_publisher(JointState, "drive/command", data_qos()))
        probe.spin_for(1.0)
        probe.node.destroy_publisher(rogue.pop())
        probe.spin_for(1.0)
        codes = cluster.stop_all()
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    assert len(answered) > 0.5 * rate_hz, len(answered)
    applied = [(round(s / dt_ns), m.effort[1]) for s, m in zip(probe.sample_stamps(states), states, strict=True)]
    rogue_periods = [k for k, u in applied if u == ROGUE_V]
    assert len(rogue_periods) <= 2, rogue_periods
    caught = int(re.findall(r"second source on drive/command at sample (\d+)", drive.stderr)[0])
    lifted = int(re.findall(r"one source on drive/command again at sample (\d+)", drive.stderr)[-1])
    # Caught within two periods of its first answer. The drive's reader matches the rogue's writer
    # some time after the probe starts answering (answers written before that match are never
    # delivered), and the match or its first delivered answer is caught at the next tick.
    assert caught <= answered[0] + 2, (caught, answered[0])
    assert lifted > answered[-1]
    print(f"rogue: answered {answered[0]}..{answered[-1]}, caught at {caught}, lifted at {lifted}")
    # While it lasted, the drive held 0 V: the controller's commands were not applied either.
    blocked = [u for k, u in applied if caught < k <= answered[-1]]
    assert blocked
    assert all(u == 0.0 for u in blocked), blocked[:10]

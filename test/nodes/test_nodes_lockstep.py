"""A lock-step ROS run (four node processes) equals the offline engine sample for sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import JOINT_TOPICS
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.params import Config
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe, stamps_ns

DURATION_S = 0.5


def _by_stamp(msgs: list[JointState], field: str, n: int, dt_ns: int) -> np.ndarray:
    out = np.full(n, np.nan)
    for stamp, m in zip(stamps_ns(msgs), msgs, strict=True):
        k = round(stamp / dt_ns)
        if k < n:
            out[k] = getattr(m, field)[0]
    return out


@pytest.mark.parametrize("mode", ["inverse_model", "model_following"])
def test_lockstep_run_equals_offline_engine(tmp_path: Path, mode: str) -> None:
    domain = fresh_domain()
    params = {
        "timing.mode": "lockstep",
        "timing.wait_subscribers": 1,
        "reference.duration": DURATION_S,
        "compensation.mode": mode,
        "timing.lockstep_peers": "controller model reference",  # no recorder: the probe records
    }
    cluster = Cluster(domain, tmp_path)
    # The probe records 7 topics of a loop that runs as fast as it can: under SCHED_FIFO (if
    # permitted) its spin keeps up with the loop.
    probe = Probe(domain, rt_priority=5)
    rec = {t: probe.record(t, JointState) for t in JOINT_TOPICS}
    try:
        ref = cluster.start("reference", params)
        cluster.start("model", params)
        cluster.start("controller", params)
        drive = cluster.start("drive", {**params, "timing.drive_state_subscribers": 4})
        config = Config.from_values(params)
        expected = simulate(config)
        n = len(expected.signals["t"])
        probe.wait_for(lambda: ref.proc.poll() is not None, 60.0, "the reference node to finish ('reference done')")
        assert ref.proc.returncode == 0, ref.stderr
        assert "reference done" in ref.stderr
        probe.wait_for(lambda: all(len(rec[t]) >= n for t in JOINT_TOPICS), 20.0, f"{n} samples on every topic")
        codes = cluster.stop_all()
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    dt_ns = round(config.control.dt_s * 1e9)
    sig = expected.signals
    theta = _by_stamp(rec["drive/state"], "position", n, dt_ns)
    assert not np.isnan(theta).any(), "a drive/state sample is missing"
    assert np.max(np.abs(theta - sig["theta"])) <= 1e-9
    np.testing.assert_allclose(_by_stamp(rec["drive/state"], "velocity", n, dt_ns), sig["omega"], rtol=0, atol=1e-7)
    np.testing.assert_allclose(_by_stamp(rec["drive/command"], "effort", n, dt_ns), sig["voltage"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(_by_stamp(rec["reference"], "position", n, dt_ns), sig["reference"], rtol=0, atol=0)
    np.testing.assert_allclose(_by_stamp(rec["model/state"], "position", n, dt_ns), sig["model_theta"], atol=1e-12)
    np.testing.assert_allclose(
        _by_stamp(rec["drive/friction"], "effort", n, dt_ns), sig["friction_torque"], rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(
        _by_stamp(rec["controller/compensation"], "effort", n, dt_ns), sig["u_comp"], rtol=0, atol=1e-9
    )
    # Every sample exactly once on the loop's topics (nothing dropped, nothing duplicated).
    for t in ("drive/state", "drive/command", "reference"):
        ks = [round(s / dt_ns) for s in stamps_ns(rec[t])]
        assert ks[:n] == list(range(n)), t
    rep = drive.timing_report()
    assert rep["counters"]["deadline_misses"] == 0

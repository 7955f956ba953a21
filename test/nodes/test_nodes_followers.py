"""An overloaded follower sheds load, and counts it (as in the 1 kHz soak, benchmarks/soak.py).

The model and the reference follow the drive in real time. A follower that cannot keep up must
neither build a backlog (memory, a stale model, a shutdown stuck behind thousands of publishes)
nor lose samples silently. The test freezes both followers with SIGSTOP for FREEZE_S, 20 lag
budgets at RATE_HZ, while the drive runs on; then SIGCONT. Expected for each follower:

* it resumes at the present: the last sample it skipped is within lead + follower_max_lag (and a
  few samples of timing slack) of the drive's sample at the resume;
* every sample it did not publish is counted in ``skipped_samples``: the samples missing in what
  a probe received equal the counter exactly;
* only samples of the frozen window are missing; SIGINT still ends it with exit 0.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe

RATE_HZ = 250.0
DT_NS = round(1e9 / RATE_HZ)
MAX_LAG = 10  # samples (40 ms)
LEAD = 2
FREEZE_S = 0.8  # 200 samples: 20 lag budgets
DURATION_S = 4.0


def _ks(probe: Probe, msgs: list[JointState]) -> list[int]:
    return sorted({round(s / DT_NS) for s in probe.sample_stamps(msgs)})


def _missing(ks: list[int]) -> int:
    """Samples absent between the first and the last received one."""
    return ks[-1] - ks[0] + 1 - len(ks) if ks else 0


def test_frozen_followers_resume_at_the_present_and_count_what_they_skipped(tmp_path: Path) -> None:
    domain = fresh_domain()
    params = {
        "timing.mode": "realtime",
        "timing.wait_subscribers": 1,  # the followers wait for the probe; drive and controller below do not
        "timing.follower_max_lag": MAX_LAG,
        "timing.model_lead": LEAD,
        "reference.duration": DURATION_S,
        "control.rate_hz": RATE_HZ,
        "timing.rt_priority": 10,  # the drive keeps its rate while the followers are frozen
    }
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain, rt_priority=5)
    rec = {t: probe.record(t, JointState) for t in ("drive/state", "reference", "model/state", "model/command")}
    try:
        ref = cluster.start("reference", params)
        model = cluster.start("model", params)
        loop = {**params, "timing.wait_subscribers": 0}
        cluster.start("controller", loop)
        # The followers publish nothing before the drive's sample 0: make sure the probe hears them.
        probe.wait_matched(("reference", "model/state", "model/command"), 60.0)
        cluster.start("drive", {**loop, "timing.drive_state_subscribers": 4})  # + the probe
        probe.wait_for(lambda: len(rec["reference"]) >= RATE_HZ * 1.0, 60.0, "one second of the run")
        for p in (ref, model):
            p.proc.send_signal(signal.SIGSTOP)
        frozen_at = time.monotonic()
        probe.spin_for(FREEZE_S)
        for p in (ref, model):
            p.proc.send_signal(signal.SIGCONT)
        resumed_at = time.monotonic()
        probe.wait_for(lambda: ref.proc.poll() is not None, 60.0, "the reference to finish")
        assert ref.proc.returncode == 0, ref.stderr
        probe.spin_for(0.3)
        codes = cluster.stop_all()
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert all(rc == 0 for rc in codes.values()), (codes, model.stderr[-2000:])
    assert no_traceback(*(p.stderr for p in cluster.procs))

    def newest_drive_k(at: float) -> int:
        """Newest drive sample the probe had received by monotonic time ``at``."""
        got = [m for m, t in zip(rec["drive/state"], probe.arrivals["drive/state"], strict=True) if t <= at]
        return max(_ks(probe, got))

    k_freeze, k_resume = newest_drive_k(frozen_at), newest_drive_k(resumed_at)
    assert k_resume - k_freeze >= 0.5 * FREEZE_S * RATE_HZ, (k_freeze, k_resume)  # the drive ran on
    for name, node, topics in (("reference", ref, ("reference",)), ("model", model, ("model/state", "model/command"))):
        skipped = int(node.timing_report()["counters"].get("skipped_samples", 0))
        # Frozen for ~200 samples with a budget of lead + 10: most of them are shed...
        assert skipped >= 0.5 * (k_resume - k_freeze), (name, skipped, k_freeze, k_resume)
        for topic in topics:
            ks = _ks(probe, rec[topic])
            assert ks[0] == 0, (topic, ks[:3])
            # ... and none silently: what the probe misses is exactly what the follower counted.
            assert _missing(ks) == skipped, (topic, _missing(ks), skipped)
            present = set(ks)
            absent = [k for k in range(ks[-1]) if k not in present]
            # Only samples of the frozen window are missing (a follower lags by <= lead + lag + a few).
            assert absent[0] >= k_freeze - LEAD - MAX_LAG - 5, (topic, absent[0], k_freeze)
            assert absent[-1] <= k_resume, (topic, absent[-1], k_resume)
            # It resumed at the present: the last skipped sample is within its budget of the
            # drive's sample at the resume, not a backlog worked off slowly.
            assert absent[-1] >= k_resume - LEAD - MAX_LAG - 10, (topic, absent[-1], k_resume)
            # Every sample after the window was published, to the end of the run.
            assert ks[-1] >= round(DURATION_S * RATE_HZ), (topic, ks[-1])

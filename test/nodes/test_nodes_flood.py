"""A flood of oversized arrays on a loop input is rejected without lasting memory growth.

The drive (input ``drive/command``) and the controller (input ``drive/state``), each alone in real
time, get JointStates with 8 MB effort arrays (system.flood) as fast as the in-test probe can
publish them for :data:`FLOOD_S`, then one every 0.1 s until the node has rejected one (``<topic>:
length`` in its diagnostics). It keeps running and publishing diagnostics, and its resident memory
grows by at most :data:`BOUND_MIB` at any sample during the flood and after it (the 60 s flood is
benchmarks/bench_flood.py).
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from nodes_support import Cluster, no_traceback
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe
from dc_servo_friction.system.flood import Flood, rss_mib
from dc_servo_friction.system.probe import DIAGNOSTICS_DEPTH

FLOOD_S = 6.0
#: Resident memory growth [MiB] a flood may cause (the safety requirement's bound).
BOUND_MIB = 50.0
START_S = 120.0


def _rejected(probe: Probe, node: str, topic: str) -> int:
    """The newest ``<topic>: length`` counter of ``node``'s diagnostics (0 before any)."""
    d = probe.diagnostics_of(node)
    return int(d[-1].get(f"{topic}: length", "0")) if d else 0


@pytest.mark.parametrize(("node", "topic"), [("drive", "drive/command"), ("controller", "drive/state")])
def test_a_flood_of_oversized_arrays_is_rejected_without_memory_growth(node: str, topic: str, tmp_path: Path) -> None:
    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain)
    probe.record("diagnostics", DiagnosticArray, depth=DIAGNOSTICS_DEPTH)
    if node == "controller":
        probe.record("drive/command", JointState)  # the controller starts once its command has a reader
    params = {"timing.mode": "realtime", "timing.diagnostics_period": 0.5}
    if node == "drive":
        params["timing.drive_state_subscribers"] = 0
    during: list[float] = []
    try:
        proc = cluster.start(node, params)
        flood = Flood(probe, topic)
        flood.wait_matched(START_S)
        if node == "drive":
            probe.wait_for(lambda: DRIVE_STARTED in proc.stderr, START_S, "the drive to start")
        probe.wait_for(lambda: bool(probe.diagnostics_of(node)), START_S, f"the {node}'s diagnostics")
        before: list[float] = []
        for _ in range(5):
            probe.spin_for(0.2)
            before.append(rss_mib(proc.pid))
        flood.run(FLOOD_S, lambda: during.append(rss_mib(proc.pid)))
        # A flood's fragments crowd each other out of the shallow input history, so few of its
        # messages arrive whole (the bound at work); paced ones do, and each must be rejected.
        flood.until(lambda: _rejected(probe, node, topic) > 0, 20.0, f"the {node} to reject an oversized message")
        during.append(rss_mib(proc.pid))
        flood.close()
        n_diag = len(probe.diagnostics_of(node))
        probe.wait_for(lambda: len(probe.diagnostics_of(node)) > n_diag + 1, 10.0, f"the {node} to go on reporting")
        after = rss_mib(proc.pid)
        alive = proc.poll() is None
        codes = cluster.stop_all()
    finally:
        probe.close()
        cluster.stop_all()
    assert alive
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    base = statistics.median(before)
    print(
        f"{node}: {flood.published} messages of {flood.message_bytes / 1e6:g} MB in {FLOOD_S:g} s, "
        f"{_rejected(probe, node, topic)} rejected; RSS {base:.1f} MiB before, {max(during):.1f} peak, "
        f"{after:.1f} after"
    )
    assert flood.published > 0
    assert len(during) >= 5  # sampled through the flood (after a publish at most every 0.25 s)
    assert max(during) - base <= BOUND_MIB, (base, during)
    assert after - base <= BOUND_MIB, (base, after)

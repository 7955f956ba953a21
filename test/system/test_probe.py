"""The probe's real-time priority stays with the probe: processes started beside it do not inherit it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

from dc_servo_friction.rosenv import private_domain_id
from dc_servo_friction.system import Probe

_POLICY = "import os; print(os.sched_getscheduler(0))"


def test_a_probes_sched_fifo_is_not_inherited_by_the_processes_it_starts() -> None:
    probe = Probe(private_domain_id(), rt_priority=5)
    try:
        if not probe._rt:
            pytest.skip("SCHED_FIFO is not permitted here (needs CAP_SYS_NICE)")
        assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 5
        child = subprocess.run([sys.executable, "-c", _POLICY], capture_output=True, text=True, check=True, timeout=60)
        assert int(child.stdout) == os.SCHED_OTHER
    finally:
        probe.close()
    assert os.sched_getscheduler(0) == os.SCHED_OTHER

"""Shutdown is bounded: a node stuck after SIGINT exits 1 after timing.stop_timeout with its stacks.

The watchdog is the one a node arms (nodes.process.StopFlag / arm_stop_watchdog). The stuck part is
a C call that keeps the GIL (``ctypes.PyDLL``): the worst case, in which no Python thread could
run. The process sends itself SIGINT through the node's own handler, as `dc-servo run` does.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

pytest.importorskip("rclpy")

from dc_servo_friction.core.schema import SPECS
from dc_servo_friction.system.plan import STOP_GRACE_S

STUCK_AFTER_SIGINT = """
import ctypes, os, signal, sys
from dc_servo_friction.nodes.process import StopFlag
stop = StopFlag()
stop.watchdog_s = {timeout}
signal.signal(signal.SIGINT, stop.set)
os.kill(os.getpid(), signal.SIGINT)
while not stop:
    pass
print("stop requested", flush=True)
ctypes.PyDLL(None).sleep(60)  # stuck in C with the GIL held (a hung teardown)
print("not reached", flush=True)
"""


def _run(code: str, limit_s: float = 50.0) -> tuple[subprocess.CompletedProcess[str], float]:
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=limit_s, check=False
    )
    return proc, time.monotonic() - start


def test_a_node_stuck_after_sigint_exits_1_with_its_stacks_after_the_stop_timeout() -> None:
    timeout_s = 1.5
    proc, wall = _run(STUCK_AFTER_SIGINT.format(timeout=timeout_s))
    assert proc.returncode == 1, (proc.returncode, proc.stdout, proc.stderr)
    assert "stop requested" in proc.stdout
    assert "not reached" not in proc.stdout
    assert "Timeout (0:00:01.500000)!" in proc.stderr, proc.stderr
    assert 'File "<string>", line 11 in <module>' in proc.stderr, proc.stderr  # where it was stuck
    # Import of rclpy (~1.5 s) + the timeout; far below the 60 s it would otherwise hang.
    assert wall < 30.0


def test_without_a_stop_request_the_watchdog_is_not_armed() -> None:
    proc, _ = _run(
        """
        import ctypes
        from dc_servo_friction.nodes.process import StopFlag
        stop = StopFlag()
        stop.watchdog_s = 0.2
        ctypes.PyDLL(None).usleep(1_000_000)  # 1 s, five times the watchdog time: nothing fires
        print("done", flush=True)
        """
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "done"
    assert "Timeout" not in proc.stderr


def test_the_stop_timeout_is_a_bounded_read_only_parameter_below_the_run_grace() -> None:
    spec = SPECS["timing.stop_timeout"]
    assert spec.read_only
    assert spec.unit == "s"
    # `dc-servo run` escalates to SIGTERM STOP_GRACE_S after SIGINT: a node has ended (or fired) by then.
    assert 0.0 < float(spec.default) < STOP_GRACE_S

"""nodes.teardown.exit_after: the process ends with the given code even while a C call holds the GIL."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")

STUCK = """
import ctypes, sys
from dc_servo_friction.nodes.teardown import exit_after
print("armed", exit_after(float(sys.argv[1]), int(sys.argv[2])), flush=True)
ctypes.PyDLL(None).sleep(30)  # a C call that keeps the GIL, like a livelocked middleware teardown
print("not reached")
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX timers with SIGEV_THREAD: Linux only")
@pytest.mark.parametrize("code", [0, 3])
def test_exit_after_ends_a_process_stuck_in_c_with_its_code(code: int) -> None:
    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", STUCK, "0.2", str(code)], capture_output=True, text=True, timeout=20, check=False
    )
    elapsed = time.monotonic() - start
    assert done.stdout.splitlines() == ["armed True"], done.stderr
    assert done.returncode == code
    assert elapsed < 10.0  # 0.2 s plus the interpreter start-up on a loaded machine; the C call sleeps 30 s


def test_a_process_that_ends_first_keeps_its_own_exit_code() -> None:
    code = "import sys\nfrom dc_servo_friction.nodes.teardown import exit_after\nexit_after(5.0, 0)\nsys.exit(4)"
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=20, check=False)
    assert done.returncode == 4, done.stderr
    assert time.monotonic() - start < 5.0

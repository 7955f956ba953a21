"""The test run's /dev/shm cleanup removes only the Fast DDS files its own processes left, and none in use."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from shm_support import SHM_DIR, ShmTracker

pytestmark = pytest.mark.skipif(not SHM_DIR.is_dir(), reason="no /dev/shm")

#: A child that creates the file named by argv[1], keeps it open and mapped, says so, and waits to be killed.
HOLDER = """
import mmap, sys, time
f = open(sys.argv[1], "w+b"); f.write(b"x" * 4096); f.flush()
m = mmap.mmap(f.fileno(), 4096)
print("ready", flush=True)
time.sleep(120)
"""


def _hold(path: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


def test_tracker_removes_what_its_killed_child_left_and_keeps_the_rest() -> None:
    tag = uuid.uuid4().hex[:12]
    killed = SHM_DIR / f"fastrtps_selftest_{tag}_killed"
    alive = SHM_DIR / f"fastrtps_selftest_{tag}_alive"
    foreign = SHM_DIR / f"fastrtps_selftest_{tag}_foreign"
    foreign.write_bytes(b"")  # made by this process but never mapped or open by a tracked process
    victim, survivor = _hold(killed), _hold(alive)
    tracker = ShmTracker(os.getpid())
    try:
        tracker.scan()
        assert {str(killed), str(alive)} <= tracker.seen
        assert str(foreign) not in tracker.seen
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=10)
        assert killed.exists()  # a SIGKILLed process leaves its file behind
        removed = tracker.remove_stale()
        assert str(killed) in removed
        assert not killed.exists()
        assert alive.exists(), "a file a live process holds was removed"
        assert foreign.exists(), "a file no tracked process held was removed"
    finally:
        survivor.kill()
        survivor.wait(timeout=10)
        victim.kill()
        victim.wait(timeout=10)
        for path in (killed, alive, foreign):
            path.unlink(missing_ok=True)

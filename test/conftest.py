"""Hygiene of the whole test run: its ROS network, and the shared memory its processes leave behind.

* ``ros_network`` (session, autouse) keeps every test and every child process on loopback in a ROS domain of
  this run's own.
* :class:`~shm_support.ShmTracker` removes, at the end of the run, the Fast DDS files in /dev/shm that the run's own
  processes left behind (killed on purpose) and that no process uses.

The installed copies of the package (``colcon_install``, ``pip_prefix``) are fixtures of test/packaging/.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from types import FrameType

import pytest
from shm_support import SHM_DIR, ShmTracker

from dc_servo_friction.rosenv import ros_env

# Tiny matrix calls (margins, filters) run 15x slower on a loaded machine when OpenBLAS spreads them over
# threads; one thread for every test and child process (set before numpy is imported by any test).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

#: Variables that could send DDS traffic off this machine or change the middleware behind the tests' back.
OFF_LOOPBACK_VARS = ("ROS_STATIC_PEERS", "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


# --- ROS network hygiene --------------------------------------------------------------------------------


def _isolated_ros_vars() -> dict[str, str]:
    """Return this run's ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_DOMAIN_ID.

    An already set ROS_DOMAIN_ID is kept; else :func:`~dc_servo_friction.rosenv.pick_domain_id` picks one
    from this (pytest) process id, which is what ``ros_env`` does.
    """
    env = ros_env(force_localhost=True)
    return {key: env[key] for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}


@pytest.fixture(scope="session", autouse=True)
def ros_network() -> Iterator[dict[str, str]]:
    """Keep DDS on loopback in this run's own domain, for every test and every process a test starts.

    Yields the variables set (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, ``ROS_DOMAIN_ID``); child
    processes inherit them from ``os.environ``.
    """
    with pytest.MonkeyPatch.context() as patch:
        ros_vars = _isolated_ros_vars()
        for key, value in ros_vars.items():
            patch.setenv(key, value)
        for key in OFF_LOOPBACK_VARS:
            patch.delenv(key, raising=False)
        yield ros_vars


# --- A hung test fails instead of hanging the run ----------------------------------------------------------

#: Longest one test's call may take [s]; the slowest take under a minute. Then every thread's stack is printed
#: and the test fails with TimeoutError, so its own cleanup (stopping its processes) still runs.
TEST_TIMEOUT_S = 300


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Iterator[None]:
    """Arm SIGALRM for :data:`TEST_TIMEOUT_S` around each test's call (the main thread runs it)."""

    def expire(signum: int, frame: FrameType | None) -> None:
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        msg = f"{item.nodeid} took longer than {TEST_TIMEOUT_S} s (every thread's stack is above)"
        raise TimeoutError(msg)

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(TEST_TIMEOUT_S)
    try:
        return (yield)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def pytest_configure(config: pytest.Config) -> None:
    """Apply the same variables before collection, for test modules that touch ROS when imported."""
    os.environ.update(_isolated_ros_vars())
    for key in OFF_LOOPBACK_VARS:
        os.environ.pop(key, None)


_SHM_TRACKER = pytest.StashKey[ShmTracker]()


def pytest_sessionstart(session: pytest.Session) -> None:
    """Start tracking this run's Fast DDS files in /dev/shm."""
    if SHM_DIR.is_dir() and Path("/proc/self/maps").exists():
        tracker = ShmTracker(os.getpid())
        tracker.start()
        session.config.stash[_SHM_TRACKER] = tracker


def pytest_unconfigure(config: pytest.Config) -> None:
    """Remove the Fast DDS files that this run's processes left behind and no process uses."""
    tracker = config.stash.get(_SHM_TRACKER, None)
    if tracker is not None:
        tracker.stop()
        tracker.remove_stale()


def pytest_report_header() -> str:
    """Say which ROS domain this run uses (the one ``ros_network`` sets), to find its traffic."""
    ros_vars = _isolated_ros_vars()
    return f"ROS: ROS_DOMAIN_ID={ros_vars['ROS_DOMAIN_ID']}, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"

"""Hygiene of the whole test run: its ROS network, its threads, and the shared memory its processes leave.

* ``ros_network`` (session, autouse) keeps every test and every child process on loopback in a ROS domain of
  this run's own.
* :class:`ShmTracker` removes, at the end of the run, the Fast DDS files in /dev/shm that the run's own
  processes left behind (killed on purpose) and that no process uses.

The installed copies of the package (``colcon_install``, ``pip_prefix``) are fixtures of test/packaging/.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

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


def pytest_configure(config: pytest.Config) -> None:
    """Apply the same variables before collection, for test modules that touch ROS when imported."""
    os.environ.update(_isolated_ros_vars())
    for key in OFF_LOOPBACK_VARS:
        os.environ.pop(key, None)


#: Where Fast DDS keeps its shared-memory segments, port semaphores and lock files.
SHM_DIR = Path("/dev/shm")
#: Names of the Fast DDS files there: segments and ports (``fastrtps_*``) and their semaphores.
FASTDDS_SHM_PREFIXES = ("fastrtps_", "sem.fastrtps_")
#: Seconds between two looks at what this run's processes have mapped or open.
SHM_SCAN_PERIOD_S = 0.5
_SHM_TRACKER = pytest.StashKey["ShmTracker"]()


def _shm_files_of(pid: int | str) -> set[str]:
    """Paths under /dev/shm that process ``pid`` has mapped or open (empty if it is gone or not readable)."""
    proc = Path("/proc") / str(pid)
    found: set[str] = set()
    try:
        maps = (proc / "maps").read_text().splitlines()
        fds = list((proc / "fd").iterdir())
    except OSError:  # gone, or not ours to read
        return found
    found.update(line.split(maxsplit=5)[-1].removesuffix(" (deleted)") for line in maps if "/dev/shm/" in line)
    for fd in fds:  # one closed fd must not hide the others
        with contextlib.suppress(OSError):
            found.add(os.readlink(fd))
    return {path for path in found if path.startswith(f"{SHM_DIR}/")}


def _shm_in_use() -> set[str]:
    """Paths under /dev/shm that some process on the machine has mapped or open."""
    used: set[str] = set()
    for proc in Path("/proc").glob("[0-9]*"):
        used |= _shm_files_of(proc.name)
    return used


def _descendants(root: int) -> set[int]:
    """Process ids of ``root`` and every live process below it (by parent pid)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            # "pid (comm) state ppid ...": comm may hold spaces and parentheses, so split after its last ")".
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(stat.parent.name))
    found, todo = {root}, [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


class ShmTracker:
    """Record the Fast DDS files in /dev/shm that this test run's own processes map or open.

    Tests kill node processes on purpose (SIGKILL fault injection), and a killed process leaves its Fast
    DDS segments and port files in /dev/shm; piled up over runs, they slow discovery. Fast DDS names
    its segments at random, so the name does not say whose a file is. A thread looks every
    :data:`SHM_SCAN_PERIOD_S` at the pytest process and its descendants and remembers the Fast DDS files
    they hold; :meth:`remove_stale` removes, at the end, those of them that no process on the machine
    still uses. Files of other programs and of other test runs are never touched.
    """

    def __init__(self, root: int) -> None:
        """Track the files of process ``root`` and its descendants (call :meth:`start`)."""
        self.root = root
        self.seen: set[str] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="shm-tracker", daemon=True)

    def scan(self) -> None:
        """Look once at what the tracked processes hold now."""
        for pid in _descendants(self.root):
            self.seen |= {p for p in _shm_files_of(pid) if Path(p).name.startswith(FASTDDS_SHM_PREFIXES)}

    def _loop(self) -> None:
        while not self._stop.wait(SHM_SCAN_PERIOD_S):
            self.scan()

    def start(self) -> None:
        """Start the background scans."""
        self.scan()
        self._thread.start()

    def stop(self) -> None:
        """Stop the background scans (one last scan included)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.scan()

    def remove_stale(self) -> list[str]:
        """Remove the tracked files that still exist and that no process uses; return their paths."""
        used = _shm_in_use()
        removed = []
        for path in sorted(self.seen - used):
            with contextlib.suppress(FileNotFoundError):
                Path(path).unlink()
                removed.append(path)
        return removed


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

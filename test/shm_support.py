"""The test run's cleanup of Fast DDS shared memory: only the files its own processes held, none in use.

Used by test/conftest.py (started at session start, applied at the end) and tested by
test/test_shm_tracker.py.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

#: Where Fast DDS keeps its shared-memory segments, port semaphores and lock files.
SHM_DIR = Path("/dev/shm")
#: Names of the Fast DDS files there: segments and ports (``fastrtps_*``) and their semaphores.
FASTDDS_SHM_PREFIXES = ("fastrtps_", "sem.fastrtps_")
#: Seconds between two looks at what this run's processes have mapped or open.
SHM_SCAN_PERIOD_S = 0.5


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

"""Stopping node processes: one at a time, each only after the previous one has exited.

Why not all at once: ROS 2 Jazzy's Fast DDS (2.14) can livelock when a participant is destroyed
while a discovery callback runs. ``rmw_fastrtps`` destroys the participant with
``DomainParticipant::set_listener(nullptr)``, which waits, with an infinite timeout, for running
discovery callbacks to end. Read from the disassembly: the deadline
``steady_clock::time_point::max()`` overflows when it is converted to the system clock, so
``pthread_cond_timedwait`` returns at once and the thread spins while holding the participant's
mutex (gdb caught it in ``clock_gettime`` inside that loop, not asleep). A discovery callback already inside
(``onReaderDiscovery`` when a peer removes a reader) needs that mutex to finish, and it never
gets it. This was caught with gdb in ``benchmarks/bench_stop.py``, which SIGINTs all five nodes at
once. The discovery traffic that triggers it is the peers' own teardown, so stopping peers
together is what exposes it. ``dc-servo run``, the benchmarks and the tests therefore stop nodes
in order, one at a time. A node stuck anyway still ends itself by its ``timing.stop_timeout``
watchdog (stacks, exit 1).
"""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Iterable
from typing import Protocol

#: After a node has exited, wait this long [s] before signalling the next: its departure
#: (endpoint and participant removal) is handled by the peers while they still run normally.
SETTLE_S = 0.05


class Stoppable(Protocol):
    """What is needed of a process (``subprocess.Popen`` has it)."""

    def poll(self) -> int | None:
        """Exit code, or None while running."""

    def send_signal(self, sig: int) -> None:
        """Send ``sig`` to the process."""


def stop_one(proc: Stoppable, grace_s: float, term_s: float = 2.0, kill_s: float = 5.0) -> None:
    """SIGINT; SIGTERM if still running after ``grace_s`` [s]; SIGKILL after ``term_s`` more; wait ``kill_s``."""
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, term_s), (signal.SIGKILL, kill_s)):
        if proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
        end = time.monotonic() + wait_s
        while proc.poll() is None and time.monotonic() < end:
            time.sleep(0.01)


def stop_in_order(procs: Iterable[Stoppable], grace_s: float, term_s: float = 2.0, kill_s: float = 5.0) -> None:
    """:func:`stop_one` for each process in turn; the next is signalled :data:`SETTLE_S` after the exit."""
    for proc in procs:
        if proc.poll() is None:
            stop_one(proc, grace_s, term_s, kill_s)
            time.sleep(SETTLE_S)

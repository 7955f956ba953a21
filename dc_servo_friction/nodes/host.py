"""Node loops as generators of waits, and the one scheduler that runs one or several of them in a process.

A node's loop (:meth:`~dc_servo_friction.nodes.base.ServoNode.steps`) does its own work between
waits and *yields* each wait instead of spinning the executor itself: ``(ONCE, t)`` spins until one
callback ran or ``t`` [s] passed, ``(BATCH, t)`` runs every callback of ``t`` s in one call,
``(SLEEP, t)`` needs no callback, only the time. It ends by returning its exit code. So the same loop
runs alone in its process (``ros2 run dc_servo_friction drive``) or beside other nodes in one process
(the container ``servo``, ``dc-servo run --layout composed``): :func:`run_loops` is the one scheduler.

With one loop every wait is carried out as asked, as before composition. With several, the process
waits for the shortest of their waits; it spins for one callback unless all of them asked for the same
kind; after every wait each loop, in the order given (the drive's first: it keeps the deadlines), is
resumed at once. A loop resumed early sees that its time has not come and yields again; every loop
checks its own clock, so resuming it early changes nothing it does.

The process ends when one loop ends (a stop request ends each of them at its next resume; the
reference ends after its last sample): the others are closed (their ``finally`` runs) and the exit code
is the first non-zero code of the loops that ended, else 0.
"""

from __future__ import annotations

import time
from collections.abc import Generator, Sequence
from typing import Any, Literal

from rclpy.task import Future

#: Spin until one callback ran or the time passed.
ONCE: Literal["once"] = "once"
#: Run every callback that becomes ready within the time, in one call (the EventsExecutor: in C++).
BATCH: Literal["batch"] = "batch"
#: Let the time pass; no callback is needed meanwhile.
SLEEP: Literal["sleep"] = "sleep"
#: What a loop waits for: (kind, longest wait [s]).
Wait = tuple[Literal["once", "batch", "sleep"], float]
#: A node's loop: yields its waits, returns its exit code.
Steps = Generator[Wait, None, int]

#: The busy-wait of a real-time loop: look at the callbacks, do not wait.
POLL: Wait = (ONCE, 0.0)


def combine(waits: Sequence[Wait]) -> Wait:
    """One wait for several loops: the shortest, of their common kind, else :data:`ONCE`."""
    if len(waits) == 1:
        return waits[0]
    kind = waits[0][0]
    if any(w[0] != kind for w in waits):
        kind = ONCE
    return kind, min(w[1] for w in waits)


def spin_batch(executor: Any, timeout_s: float) -> None:
    """Run every callback that becomes ready within ``timeout_s`` [s], then return.

    With the EventsExecutor the whole batch runs in C++ (one call instead of one ``spin_once``
    round trip through Python per message). A stop signal is seen within ``timeout_s``.
    """
    executor.spin_until_future_complete(Future(), timeout_sec=timeout_s)


def carry_out(executor: Any, wait: Wait) -> None:
    """Wait as ``wait`` says, on ``executor``."""
    kind, t = wait
    if kind == ONCE:
        executor.spin_once(timeout_sec=max(t, 0.0))
    elif kind == BATCH:
        spin_batch(executor, max(t, 0.0))
    elif t > 0:
        # A sleep, not a spin: building a wait set costs more CPU than a follower's deferred publish.
        time.sleep(t)


def run_loops(executor: Any, loops: Sequence[Steps]) -> int:
    """Run ``loops`` on ``executor`` until one of them ends; return the exit code (see the module docstring)."""
    waits: list[Wait] = []
    codes: list[int] = []
    live: list[Steps] = []
    for loop in loops:
        try:
            waits.append(next(loop))
            live.append(loop)
        except StopIteration as end:
            codes.append(int(end.value or 0))
    try:
        while not codes:
            carry_out(executor, combine(waits))
            for i, loop in enumerate(live):
                try:
                    waits[i] = next(loop)
                except StopIteration as end:
                    codes.append(int(end.value or 0))
    finally:
        for loop in live:
            loop.close()
    return next((c for c in codes if c != 0), 0)

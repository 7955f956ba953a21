"""A live set's whole-loop check, off the executor thread (no rclpy).

A live change of the loop keys needs the gain decision of the new loop (core.engine.gain_for: the
schedule, then the whole-loop guard), which costs milliseconds to seconds. Computed inside the set's
callback it would hold the executor, and with it the loop, for that long (the drive then goes to its
safe state). The controller and the model therefore run it here, in a thread of its own, while the
loop runs on with the old values; the change applies from its switch sample (core.switch), which lies
:data:`~dc_servo_friction.core.switch.SWITCH_LEAD_S` after the set, time the check has to finish.

The thread gives way to the loop: it runs under ordinary scheduling (SCHED_OTHER), whatever real-time
priority the node's threads have, so a real-time loop thread always runs before it; and while it runs
the interpreter hands the GIL over every :data:`SWITCH_INTERVAL_S` (instead of every 5 ms), so a
callback of the loop waits for it at most about that long. It keeps the process's nice value: at nice 19
it got so little CPU beside the other nodes of a loaded 2-core machine that its check missed the lead.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import sys
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import TypeVar

from dc_servo_friction.core.engine import decision_inputs, positive_gain
from dc_servo_friction.core.loop import loop_key
from dc_servo_friction.core.params import Config

T = TypeVar("T")

#: How often [s] the interpreter hands the GIL over while a check runs (Python's default is 5 ms).
SWITCH_INTERVAL_S = 2e-4

_lock = threading.Lock()
_running = 0
_default_interval = sys.getswitchinterval()


def _give_way() -> None:
    """Ordinary scheduling for the calling thread only (on Linux a thread id names one thread)."""
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_OTHER, os.sched_param(0))


def _interval(delta: int) -> None:
    global _running  # noqa: PLW0603 - one process-wide count of running checks
    with _lock:
        _running += delta
        sys.setswitchinterval(SWITCH_INTERVAL_S if _running > 0 else _default_interval)


#: Worker threads: the controller's and the model's checks of one change run side by side when composed.
WORKERS = 2
_jobs: queue.SimpleQueue[tuple[Callable[[], object], Future[object]]] = queue.SimpleQueue()
_workers: list[threading.Thread] = []


def start_workers() -> None:
    """Start the worker threads now (a node does at its start), so that no set's callback waits for one to start.

    Starting a thread waits until it runs, and the new thread keeps the GIL for a switch interval
    (5 ms by default): milliseconds a set's callback would hold the loop.
    """
    with _lock:
        while len(_workers) < WORKERS:
            worker = threading.Thread(target=_work, name="whole-loop check", daemon=True)
            worker.start()
            _workers.append(worker)


def _work() -> None:
    while True:
        fn, future = _jobs.get()
        _give_way()  # each time: the process's real-time priority may have reached this thread since
        try:
            result = fn()
        except BaseException as exc:  # handed to whoever takes the result
            _interval(-1)
            future.set_exception(exc)
        else:
            _interval(-1)
            future.set_result(result)


def off_loop(fn: Callable[[], T]) -> Future[T]:
    """Run ``fn()`` in a worker thread that gives way to the loop; its Future holds the result or the exception."""
    future: Future[T] = Future()
    future.set_running_or_notify_cancel()
    _interval(+1)  # before the job is queued: the worker hands the GIL over from its first instruction
    start_workers()
    _jobs.put((fn, future))  # type: ignore[arg-type]  # one queue for every result type
    return future


def plan_check(config: Config, base: Config | None, *, running: bool, lockstep: bool) -> tuple[bool, bool]:
    """(lead, off) for a live change from ``base`` to ``config``, the same on the controller and the model.

    ``off``: the change is prepared off the loop (the gain decision, with its whole-loop check where the
    decision's inputs changed, core.engine.decision_inputs; the controller's new core): in a running
    real-time loop, under ``control.stability_policy = clamp`` (the guard then cannot refuse), with a
    positive scheduled gain (the one refusal left, made in the set). Otherwise it is prepared in the
    set's callback, and a failure refuses the set.
    ``lead``: the change applies :data:`~dc_servo_friction.core.switch.SWITCH_LEAD_S` after the set, the
    time the preparation has: where it runs off the loop, and where the decision's inputs change.
    A change of no experiment key (``config == base``) needs neither.

    Raises:
        ConfigError: The schedule refuses the gain.
    """
    if base is not None and config == base:
        return False, False
    may_go_off = running and not lockstep and config.control.stability_policy == "clamp"
    if base is None or loop_key(config) != loop_key(base):
        # A new loop: the search of its margin limit runs off the loop too; here only whether any positive
        # gain meets the margins (one evaluation of its response), the one refusal that cannot wait.
        return True, may_go_off and positive_gain(config)
    kp = decision_inputs(config)[1]  # the loop's limit is known: microseconds
    off = may_go_off and kp > 0.0 and math.isfinite(kp)
    return off or kp != decision_inputs(base)[1], off


def accepted_for(
    accepted: tuple[Config, bool, Future[T] | None] | None, config: Config
) -> tuple[bool, Future[T] | None]:
    """What a node's check_values accepted for ``config``: (it needs a check, the check off the loop or None).

    ``accepted`` is (config, it needs a check, the check or None) as check_values kept it; a different
    or no config gives (False, None).
    """
    if accepted is not None and accepted[0] == config:
        return accepted[1], accepted[2]
    return False, None

"""A live set's preparation, in a worker process off the loop (no rclpy).

A live change of the loop keys needs the gain decision of the new loop (core.engine.gain_for: the
schedule, then the whole-loop guard), which costs milliseconds to seconds, and the controller's new
core, a millisecond or two more. Computed inside the set's callback it would hold the executor, and
with it the loop, for that long (the drive then misses commands, or goes to its safe state). So in a
running real-time loop the controller and the model prepare every change here (:func:`plan_check`)
while the loop runs on with the old values; the change applies from its switch sample (core.switch),
which lies :data:`~dc_servo_friction.core.switch.SWITCH_LEAD_S` after the set, time the work has.

The work runs in a process of its own, started with the node's process (:func:`start_workers`), not in a thread:
the check's numpy and scipy calls hold the interpreter's lock for milliseconds at a time, which no
switch interval breaks up. Measured here with a 1 kHz loop thread in one process: its wake-ups late by
p50 77 us and p99 141 us alone, by p50 545 us and p99 4.8 ms while a check ran in a thread beside it.
The worker runs under ordinary scheduling whatever real-time priority the node has, ignores SIGINT (the
node handles the stop), and dies with the node (``PR_SET_PDEATHSIG``). Jobs are module-level functions;
their arguments and results are pickled (a Config, a GainDecision and a controller core: about 3 kB).
Where no process can be started, the work runs in a thread, as before.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from dc_servo_friction.core.engine import decision_inputs, positive_gain
from dc_servo_friction.core.loop import loop_key
from dc_servo_friction.core.params import Config

T = TypeVar("T")

#: Linux prctl option: the signal a process gets when its parent dies.
_PR_SET_PDEATHSIG = 1

_lock = threading.Lock()
_executor: list[Executor] = []


def _init_worker(parent: int) -> None:
    """In the worker process: ignore SIGINT, die with the node, ordinary scheduling."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked by the node while it started us
    with contextlib.suppress(AttributeError, OSError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the node died before the line above
        os._exit(0)
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def worker_pid() -> int:
    """The process a job runs in (a job of its own: tests and the start's warm-up)."""
    return os.getpid()


def _warm() -> int:
    """The worker's first job: import the core now, not at the first set."""
    import dc_servo_friction.core.engine  # noqa: F401 - the import is the work

    return os.getpid()


def start_workers(*, fork: bool = False) -> None:
    """Start the worker process now, so that no set waits for one (a no-op once it runs).

    ``fork``: the node's process calls it before ``rclpy.init`` (nodes.process.run_nodes), while it has
    no thread but its main one: the worker is a copy of it, started in milliseconds with the core
    already imported. Otherwise (a node built by other code, with DDS threads running) it is spawned,
    a new interpreter that imports the core again (about a second of CPU). SIGINT is blocked
    meanwhile, so that a Ctrl-C to the terminal's process group cannot interrupt its start.
    """
    with _lock:
        if _executor:
            return
        method = "fork" if fork and threading.active_count() == 1 else "spawn"
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            pool = ProcessPoolExecutor(
                max_workers=1,
                mp_context=multiprocessing.get_context(method),
                initializer=_init_worker,
                initargs=(os.getpid(),),
            )
            pool.submit(_warm)  # starts the process now
            executor: Executor = pool
        except (OSError, ImportError, RuntimeError):  # no process here (no /dev/shm, a sandbox): a thread
            executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="live-set check")
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        _executor.append(executor)


def off_loop(fn: Callable[..., T], *args: Any) -> Future[T]:
    """Run ``fn(*args)`` in the worker; its Future holds the result or the exception (``fn``: module-level).

    A worker that died (killed, out of memory) fails the jobs it had (their Futures raise) and is
    replaced by a new one here.
    """
    start_workers()
    try:
        return _executor[0].submit(fn, *args)
    except BrokenProcessPool:
        with _lock:
            _executor.clear()
        start_workers()
        return _executor[0].submit(fn, *args)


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

"""A live set's preparation, in a worker process off the loop (no rclpy).

A live change of the loop keys needs the gain decision of the new loop (core.engine.gain_for: the
schedule, then the whole-loop guard), which costs milliseconds to seconds, and the controller's new
core, a millisecond or two more. Computed inside the set's callback it would hold the executor, and
with it the loop, for that long (the drive then misses commands, or goes to its safe state). So in a
running real-time loop the controller and the model prepare every change here (:func:`plan_check`)
while the loop runs on with the old values; the change applies from its switch sample (core.switch),
which lies :data:`~dc_servo_friction.core.switch.SWITCH_LEAD_S` after the set, time the work has.

The work runs in a process of its own, not in a thread: the check's numpy and scipy calls hold the
interpreter's lock for milliseconds at a time, which no switch interval breaks up. Measured here with a
1 kHz loop thread in one process: its wake-ups late by p50 77 us and p99 141 us alone, by p50 545 us and
p99 4.8 ms while a check ran in a thread beside it. The node's process forks two workers before
``rclpy.init`` (:func:`start_workers`), one per lane (:data:`LANES`: a set's own check, a change's
preparation), and talks to each over one pipe, with no helper thread. A worker runs under ordinary
scheduling whatever real-time priority the node has, ignores SIGINT (the node handles the stop), and
dies with the node (``PR_SET_PDEATHSIG``). Jobs are module-level functions;
their arguments and results are pickled (a Config, a GainDecision and a controller core: about 3 kB),
in the caller's thread. Where no worker runs, the work runs in a thread.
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
from typing import Any, Generic, TypeVar

from dc_servo_friction.core.engine import decision_inputs, gain_for, positive_gain
from dc_servo_friction.core.loop import loop_key
from dc_servo_friction.core.params import Config

T = TypeVar("T")

#: Linux prctl option: the signal a process gets when its parent dies.
_PR_SET_PDEATHSIG = 1

_lock = threading.Lock()


class Job(Generic[T]):
    """A job sent to the worker: :meth:`done` without blocking, then :meth:`result` (its value, or it raises)."""

    def __init__(self, worker: _Worker | None, outcome: tuple[bool, Any] | None = None) -> None:
        """A job of ``worker``, or one already finished with ``outcome`` (ok, value or exception)."""
        self._worker = worker
        self._outcome = outcome

    def done(self) -> bool:
        """Whether the result is here (reads what the worker has sent back, never waits)."""
        if self._outcome is None and self._worker is not None:
            self._worker.read(0.0)
        return self._outcome is not None

    def result(self, timeout: float | None = None) -> T:
        """The job's value (waiting up to ``timeout`` s, all if None); raises the job's exception."""
        if self._outcome is None and self._worker is not None:
            self._worker.read(timeout, until=self)
        if self._outcome is None:
            msg = f"the job did not finish within {timeout} s"
            raise TimeoutError(msg)
        ok, value = self._outcome
        if not ok:
            raise value
        return value  # type: ignore[no-any-return]


class _Worker:
    """One worker process and the pipe to it; results come back in the order the jobs went."""

    def __init__(self) -> None:
        self.conn, child = multiprocessing.Pipe()
        self.process = multiprocessing.get_context("fork").Process(
            target=_serve, args=(child, self.conn, os.getpid()), name="live-set worker", daemon=True
        )
        self.process.start()
        child.close()
        self.pending: list[Job[Any]] = []
        self.dead = False  # its pipe broke: it died, or is dying

    def alive(self) -> bool:
        """Whether jobs can go to it."""
        return not self.dead and self.process.is_alive()

    def submit(self, fn: Callable[..., T], args: tuple[Any, ...]) -> Job[T]:
        job: Job[T] = Job(self)
        with _lock:
            self.conn.send((fn, args))
            self.pending.append(job)
        return job

    def read(self, timeout: float | None, until: Job[Any] | None = None) -> None:
        """Hand every outcome the worker has sent back to its job; wait up to ``timeout`` s for ``until``'s.

        Each outcome goes to the job it answers (the oldest pending one), so a job its node dropped
        before it finished cannot hand its outcome to another.
        """
        with _lock:
            try:
                wait = timeout if until is not None and until in self.pending else 0.0
                while self.pending and self.conn.poll(wait):
                    outcome = self.conn.recv()
                    self.pending.pop(0)._outcome = outcome
                    wait = timeout if until is not None and until in self.pending else 0.0
            except (EOFError, OSError) as exc:  # the worker died: every job it had fails
                self.dead = True
                for job in self.pending:
                    job._outcome = (False, RuntimeError(f"the live-set worker died: {exc!r}"))
                self.pending.clear()


def _serve(conn: Any, parent_end: Any, parent: int) -> None:
    """The worker process: run each job it is sent, send back (True, value) or (False, exception)."""
    parent_end.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked by the node while it forked us
    with contextlib.suppress(AttributeError, OSError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the node died before the line above
        return
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    while True:
        try:
            fn, args = conn.recv()
        except (EOFError, OSError):  # the node is gone
            return
        try:
            outcome: tuple[bool, Any] = (True, fn(*args))
        except Exception as exc:  # handed to whoever takes the result
            outcome = (False, exc)
        conn.send(outcome)


#: The worker processes, one per lane: "check" runs a set's own check (milliseconds, nodes.livesets), "prepare" a
#: change's preparation (up to seconds), so that a set's reply never waits behind an earlier change's preparation.
LANES = ("check", "prepare")
_workers: dict[str, _Worker] = {}


def start_workers() -> bool:
    """Fork the worker processes now, if this process has no thread but its main one; True if they run.

    The node's process calls it before ``rclpy.init`` (nodes.process.run_nodes): each worker is a copy
    of it, started in milliseconds with the core already imported, and no DDS thread is copied. SIGINT
    is blocked meanwhile, so that a Ctrl-C to the terminal's process group cannot reach them before they
    ignore SIGINT. Where the process already has threads (a node built by other code), none is started
    and the work runs in a thread (:func:`off_loop`).
    """
    with _lock:
        if len(_workers) == len(LANES) and all(w.alive() for w in _workers.values()):
            return True
        _workers.clear()
        if threading.active_count() != 1:
            return False
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            for lane in LANES:
                _workers[lane] = _Worker()
        except OSError:  # no process can be started here
            _workers.clear()
            return False
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        return True


def has_worker(lane: str) -> bool:
    """Whether the worker process of ``lane`` runs (else :func:`off_loop` runs the work in a thread)."""
    worker = _workers.get(lane)
    return worker is not None and worker.alive()


def off_loop(fn: Callable[..., T], *args: Any, lane: str = "prepare") -> Job[T]:
    """Run ``fn(*args)`` off the loop: in the worker process of ``lane``, else (none) in a thread of its own.

    ``fn`` is a module-level function; its arguments and result are pickled (a Config, a GainDecision
    and a controller core are about 3 kB each). Only the pickling runs in the caller's thread.
    """
    worker = _workers.get(lane)
    if worker is not None and worker.alive():
        try:
            return worker.submit(fn, args)
        except OSError:  # its pipe broke: it died
            worker.dead = True
    return _ThreadJob(fn, args)


def warm_up(config: Config) -> None:
    """Compute the start loop's gain decision in the workers (nothing where there are none).

    The workers were forked before the node built its loop, so their caches are empty: the first live
    set's check (:func:`plan_check` of the running loop) would search the margins again, about 100 ms,
    and its preparation would check the whole loop again (a gain set that keeps the decision's inputs
    takes it from the guard's cache otherwise). A node sends its start Config once to each.
    """
    for lane, fn in (("check", decision_inputs), ("prepare", gain_for)):
        worker = _workers.get(lane)
        if worker is not None and worker.alive():
            off_loop(fn, config, lane=lane)


class _ThreadJob(Job[T]):
    """A job run in a thread of its own (no worker process here)."""

    def __init__(self, fn: Callable[..., T], args: tuple[Any, ...]) -> None:
        super().__init__(None)
        self._finished = threading.Event()
        threading.Thread(target=self._run, args=(fn, args), name="live-set check", daemon=True).start()

    def _run(self, fn: Callable[..., T], args: tuple[Any, ...]) -> None:
        try:
            self._outcome = (True, fn(*args))
        except Exception as exc:  # handed to whoever takes the result
            self._outcome = (False, exc)
        self._finished.set()

    def done(self) -> bool:
        return self._finished.is_set()

    def result(self, timeout: float | None = None) -> T:
        self._finished.wait(timeout)
        return super().result(timeout)


def plan_check(config: Config, base: Config | None, *, running: bool, lockstep: bool) -> tuple[bool, bool]:
    """(lead, off) for a live change from ``base`` to ``config``, the same on the controller and the model.

    ``off``: the change is prepared off the loop (the gain decision, with its whole-loop check where the
    decision's inputs changed, core.engine.decision_inputs; the controller's new core): in a running
    real-time loop, under ``control.stability_policy = clamp`` (the guard then cannot refuse), with a
    positive scheduled gain (the one refusal left, made in the set's check). Otherwise it is prepared in
    the set's check, and a failure refuses the set (while a real-time loop runs, that check runs off the
    loop too: nodes.livesets).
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
    accepted: tuple[Config, bool, Job[T] | None] | None, config: Config
) -> tuple[bool, Job[T] | None]:
    """What a node's check_values accepted for ``config``: (it needs a check, the check off the loop or None).

    ``accepted`` is (config, it needs a check, the check or None) as check_values kept it; a different
    or no config gives (False, None).
    """
    if accepted is not None and accepted[0] == config:
        return accepted[1], accepted[2]
    return False, None

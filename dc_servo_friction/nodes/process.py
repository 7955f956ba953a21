"""The process around a node: signals, supervisor death, executor, real-time priority, bounded shutdown.

* Executor: ``rclpy.experimental.EventsExecutor`` for drive, controller and recorder (its callbacks
  are dispatched from C++, cheaper per message than the SingleThreadedExecutor), spun by the node's
  own loop with ``spin_once(timeout)`` because in this rclpy it ignores SIGINT. The EventsExecutor
  queues one event per arriving message without a bound, so a process that cannot keep up grows
  without limit; the followers (model, reference) therefore use the wait-set SingleThreadedExecutor
  (``EXECUTOR = "waitset"``), whose only backlog is the bounded DDS history, in real time; in
  lock-step, which is flow-controlled, the EventsExecutor too (``executor_kind``).
* Signals: SIGINT/SIGTERM set a :class:`StopFlag` (rclpy's own handler is disabled), the loop ends,
  the node prints its timing statistics and the process exits 0.
* Bounded shutdown: from the stop request (the recorder: from the closed bag) the node has
  ``timing.stop_timeout`` to finish; past it a watchdog (``faulthandler``, a C thread that needs no
  GIL) prints the stacks of every thread and exits 1, so a teardown stuck in the middleware is
  reported and cannot outlive its supervisor. Teardown order: executor shutdown, node destruction,
  context shutdown. Fast DDS can livelock while a participant is destroyed (docs/fastdds-livelock.md),
  most likely when every node is stopped at once (``ros2 launch``'s Ctrl-C): once the node's work is
  flushed, the teardown has :data:`TEARDOWN_S`, after which the process exits with the node's own
  code (:mod:`dc_servo_friction.nodes.teardown`), so a livelock never becomes a watchdog exit.
"""

from __future__ import annotations

import ctypes
import faulthandler
import gc
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown

from dc_servo_friction.core.schema import ConfigError
from dc_servo_friction.nodes.base import ServoNode
from dc_servo_friction.nodes.host import run_loops
from dc_servo_friction.nodes.offloop import start_workers
from dc_servo_friction.nodes.teardown import exit_after
from dc_servo_friction.rosenv import SUPERVISOR_ENV, apply_network_defaults, claim_process, static_peers_warning

#: Exit code of a node refused because of a bad parameter (as the CLI), or next to another system (nodes.twins).
EXIT_CONFIG = 2
#: Longest middleware teardown [s] after a node's work is flushed; then the process exits with its code.
TEARDOWN_S = 0.5
#: prctl(2) option: the signal this process gets when its parent dies.
PR_SET_PDEATHSIG = 1
#: mallopt(3) option of glibc: the size from which an allocation gets pages of its own (mmap).
M_MMAP_THRESHOLD = -3
#: Allocations of at least this size [bytes] are mapped on their own, so freeing them returns the memory.
MMAP_THRESHOLD_BYTES = 256 * 1024


def follow_supervisor() -> None:
    """Get SIGTERM when the supervisor that started this node dies (Linux ``PR_SET_PDEATHSIG``).

    Only when :data:`~dc_servo_friction.rosenv.SUPERVISOR_ENV` names the parent: `dc-servo run`
    starts its nodes in a process group of their own (out of reach of the terminal's Ctrl-C), so a
    supervisor killed with SIGKILL would otherwise leave them running. Call it after the SIGTERM
    handler is installed: a supervisor that died before the request is answered with SIGTERM too.
    """
    supervisor = os.environ.get(SUPERVISOR_ENV)
    if not supervisor or not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no prctl in this libc
        return
    if str(os.getppid()) != supervisor:
        os.kill(os.getpid(), signal.SIGTERM)


def return_large_blocks() -> None:
    """Give every allocation of :data:`MMAP_THRESHOLD_BYTES` or more pages of its own (glibc ``mallopt``).

    glibc serves a large block from the heap once a block of that size has been freed (its mmap
    threshold grows up to 32 MiB), and a freed heap block stays with the process. So a node that
    received a flood of oversized messages (the middleware holds each whole while its fragments
    arrive) would keep that memory for good. Fixed, the threshold also stops growing, and a freed
    large block is unmapped. Not glibc: nothing is changed.
    """
    try:
        ctypes.CDLL(None).mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    except (OSError, AttributeError):  # pragma: no cover - no mallopt in this libc
        return


def arm_stop_watchdog(timeout_s: float) -> None:
    """Exit 1 after ``timeout_s`` unless the process has ended, printing every thread's stack first.

    A C thread (``faulthandler``) does it: it works while Python code or the middleware is stuck,
    with or without the GIL. Arming again restarts the countdown.
    """
    faulthandler.dump_traceback_later(timeout_s, repeat=False, file=sys.stderr, exit=True)


class StopFlag:
    """Set by SIGINT/SIGTERM; the node loops poll it.

    Attributes:
        signum: The signal that requested the stop, or None.
        watchdog_s: If set, the first stop request arms :func:`arm_stop_watchdog` with it.
    """

    def __init__(self) -> None:
        """Create an unset flag."""
        self.signum: int | None = None
        self.watchdog_s: float | None = None

    def __bool__(self) -> bool:
        """True once a stop was requested."""
        return self.signum is not None

    def set(self, signum: int, _frame: object = None) -> None:
        """Signal handler: request the stop (and arm the watchdog on the first request)."""
        if self.signum is None and self.watchdog_s is not None:
            arm_stop_watchdog(self.watchdog_s)
        self.signum = signum


def make_executor(kind: str = "events") -> Any:
    """The executor of ``kind`` (see the module docstring).

    ``"events"``: the EventsExecutor, or the SingleThreadedExecutor if this rclpy has none.
    ``"waitset"``: the SingleThreadedExecutor.
    """
    from rclpy.executors import SingleThreadedExecutor

    if kind == "events":
        try:
            from rclpy.experimental.events_executor import EventsExecutor

            return EventsExecutor()
        except ImportError:  # pragma: no cover - older rclpy
            pass
    elif kind != "waitset":
        msg = f"unknown executor kind {kind!r} (expected 'events' or 'waitset')"
        raise ValueError(msg)
    return SingleThreadedExecutor()


def apply_rt_priority(node: ServoNode) -> None:
    """Put every thread of this process (DDS threads included) under SCHED_FIFO at ``timing.rt_priority``.

    Threads created later inherit it. Without the permission the node logs a warning and runs on
    with ordinary scheduling. Kernel RT throttling (95 % by default) keeps a busy loop from freezing a core.
    """
    prio = node.timing.rt_priority
    if prio <= 0 or not hasattr(os, "sched_setscheduler"):
        return
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(prio))
    except (OSError, ValueError) as exc:
        node.get_logger().warning(f"timing.rt_priority = {prio}: cannot set SCHED_FIFO ({exc}); ordinary scheduling")
        return
    node.get_logger().info(f"SCHED_FIFO priority {prio} for every thread")


#: The nodes that prepare a live parameter change in a worker process (nodes.offloop).
LIVE_SET_NODES = frozenset({"controller", "model"})


def run_node(name: str, factory: Callable[[], ServoNode], argv: list[str] | None = None) -> int:
    """Process entry point of one node (its executable): :func:`run_nodes` with that node alone."""
    return run_nodes(name, [(name, factory)], argv)


def run_nodes(
    label: str, factories: Sequence[tuple[str, Callable[[], ServoNode]]], argv: list[str] | None = None
) -> int:
    """Process entry point of one node or several: init, build, loop, report, shut down; return the exit code.

    ``factories`` are (name, factory) in the order the nodes are built and their loops resumed
    (nodes.host.run_loops). One node runs on its own executor kind (``ServoNode.executor_kind``); several
    (composition) share one EventsExecutor, and every thread of the process gets the highest
    ``timing.rt_priority`` among them. Errors are printed prefixed by ``label`` (and the node's name).
    Only for a process of its own: once the nodes have run, the process ends with the returned code
    at the latest :data:`TEARDOWN_S` after their reports
    (:func:`~dc_servo_friction.nodes.teardown.exit_after`).
    """
    args = sys.argv if argv is None else argv
    stop = StopFlag()
    claim_process()
    apply_network_defaults()
    warning = static_peers_warning(os.environ)
    if warning is not None:
        print(f"{label}: warning: {warning}", file=sys.stderr, flush=True)
    if any(name in LIVE_SET_NODES for name, _ in factories):
        start_workers()  # before rclpy.init: a copy of this process, no DDS thread in it (nodes.offloop)
    return_large_blocks()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, stop.set)
    signal.signal(signal.SIGTERM, stop.set)
    follow_supervisor()
    nodes: list[ServoNode] = []
    executor: Any = None
    code = 0
    building = label
    try:
        for entry in factories:
            building = entry[0]  # named in a ConfigError's line
            nodes.append(entry[1]())
        building = label
        stop_timeout = max(n.timing.stop_timeout for n in nodes)
        from_stop = all(n.WATCHDOG_FROM_STOP for n in nodes)
        if from_stop:
            stop.watchdog_s = stop_timeout
        executor = make_executor(nodes[0].executor_kind() if len(nodes) == 1 else "events")
        for n in nodes:
            executor.add_node(n)
        apply_rt_priority(max(nodes, key=lambda n: n.timing.rt_priority))
        # Move everything allocated so far (rclpy, numpy, scipy) out of the collector's reach, so a
        # full collection during the loop does not walk it (a pause of many milliseconds otherwise).
        gc.collect()
        gc.freeze()
        for n in nodes:
            n.stop_flag = stop
            n.process_nodes = tuple(m.get_name() for m in nodes)
            if n.HOSTS_HOUSEKEEPING:
                n.housemates = [m for m in nodes if m is not n]
        code = run_loops(executor, [n.steps(stop) for n in nodes])
        if any(n.twins.refusal is not None for n in nodes):
            code = EXIT_CONFIG
        if not from_stop:
            arm_stop_watchdog(stop_timeout)
    except ConfigError as exc:
        who = building if building == label else f"{label}: {building}"
        print(f"{who}: error: {exc}", file=sys.stderr, flush=True)
        code = EXIT_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        for node in nodes:
            try:
                node.print_report()
            except Exception as exc:
                print(f"{node.get_name()}: cannot print the timing report: {exc}", file=sys.stderr)
        if nodes:
            # The work is flushed (reports printed, the recorder's bag closed): a middleware teardown
            # that livelocks (nodes.teardown) can no longer change the exit code.
            exit_after(TEARDOWN_S, code)
            # The executor lets go of the nodes' entities before they are destroyed.
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
            for node in nodes:
                node.destroy_node()
        try_shutdown()
        # A repeated SIGINT/SIGTERM during interpreter teardown must not turn exit 0 into -2:
        # Python resets its own handlers to the default at finalisation, but keeps SIG_IGN.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return code

"""One loop for the nodes of one process: the node's own, or the drive's for several (composition).

A process that hosts one node runs that node's :meth:`~dc_servo_friction.nodes.base.ServoNode.loop`.
A process that hosts several (``ros2 run dc_servo_friction servo --nodes ...``) gives them one executor
and one thread. The drive, if it is one of them, is the host: its timing loop is the process's main
loop, and it spins the executor through a :class:`SharedSpin`, so the controller's and the followers'
callbacks run inside the drive's periods (no second process to schedule between drive/state and
drive/command), and after each spin the others' :meth:`~dc_servo_friction.nodes.base.ServoNode.poll`
runs once its :meth:`~dc_servo_friction.nodes.base.ServoNode.wake_ns` is due. A spin never sleeps past
the earliest ``wake_ns``, so a follower's deferred publish leaves on time.

The one executor is the EventsExecutor. Its event queue has no bound: a process that gets less CPU
than its callbacks need (an overloaded machine) queues samples and answers them ever later; the
drive's diagnostics then report the in-time fraction with the remedies (core.degrade).

When a hosted node says it is done (the reference after its last sample, ``timing.exit_when_done``),
the drive keeps running for :data:`DONE_SAMPLES` more samples, so the answers to the last reference
sample (``drive/command``, ``drive/friction``) are published too, and then the process stops as on
SIGINT: every node prints its report and the process exits 0.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from dc_servo_friction.core.timing import NS_PER_S

if TYPE_CHECKING:
    from dc_servo_friction.nodes.base import ServoNode
    from dc_servo_friction.nodes.process import StopFlag

#: Samples the drive still runs after a hosted node is done (its answers to the last sample).
DONE_SAMPLES = 3
#: Longest wait [ns] for those samples (a drive still waiting for its peers does not advance).
DONE_WAIT_NS = 1_000_000_000
#: Longest wait [s] per topic for the readers' acknowledgements when the process ends by itself.
ACK_WAIT_S = 0.2
#: The signal number :class:`~dc_servo_friction.nodes.process.StopFlag` records for "a node is done".
DONE = 0


class SharedSpin:
    """The process's executor as the host node spins it; every spin also polls the guest nodes.

    It offers the two calls the node loops make (``spin_once``, ``spin_until_future_complete``).

    Attributes:
        executor: The executor of every node of the process.
        guests: The nodes polled after each spin (every node but the host).
        host: The node whose loop spins (None: the generic loop of :func:`host_loop`).
    """

    def __init__(self, executor: Any, guests: Sequence[ServoNode], stop: StopFlag, host: ServoNode | None) -> None:
        """Wrap ``executor``; ``stop`` is set once a guest is done and the host has answered its last samples."""
        self.executor = executor
        self.guests = list(guests)
        self.host = host
        self._stop = stop
        self._done_ns: int | None = None
        self._done_sample = 0

    def _bounded(self, timeout_sec: float | None) -> float:
        wait = (min(g.wake_ns() for g in self.guests) - time.monotonic_ns()) / NS_PER_S if self.guests else 0.1
        wait = max(0.0, wait)
        return wait if timeout_sec is None else min(timeout_sec, wait)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Run at most one ready callback, waiting at most until the earliest guest wake-up; then poll."""
        self.executor.spin_once(timeout_sec=self._bounded(timeout_sec))
        self.poll()

    def spin_until_future_complete(self, future: Any, timeout_sec: float | None = None) -> None:
        """Run callbacks until ``future`` is done or the timeout (bounded by the guests' wake-ups); then poll."""
        self.executor.spin_until_future_complete(future, timeout_sec=self._bounded(timeout_sec))
        self.poll()

    def poll(self) -> None:
        """Poll every guest that is due; stop the process once a guest is done and the host caught up."""
        now = time.monotonic_ns()
        for g in self.guests:
            if g.wake_ns() <= now and g.poll(now) and self._done_ns is None:
                self._done_ns = now
                self._done_sample = _sample(self.host)
                self.guests.remove(g)  # a done node is not polled again (its poll would repeat the end)
                break
        if self._done_ns is not None and not self._stop:
            caught_up = _sample(self.host) >= self._done_sample + DONE_SAMPLES
            if self.host is None or caught_up or now - self._done_ns > DONE_WAIT_NS:
                self._stop.signum = DONE  # the stop watchdog is armed after the acknowledgements


def _sample(node: ServoNode | None) -> int:
    """The newest sample the host published (the drive's ``published``), -1 for other hosts."""
    return int(getattr(node, "published", -1))


def host_loop(nodes: Sequence[ServoNode], executor: Any, stop: StopFlag) -> int:
    """Run the loop of ``nodes`` (one node: its own loop) until stopped; return the exit code."""
    if len(nodes) == 1:
        return nodes[0].loop(executor, stop)
    host = next((n for n in nodes if n.get_name() == "drive"), None)
    shared = SharedSpin(executor, [n for n in nodes if n is not host], stop, host)
    if host is not None:
        code = host.loop(shared, stop)
    else:
        code = 0
        while not stop:
            shared.spin_once(0.1)
    if stop.signum == DONE:
        # The process ends by itself: what is in flight reaches the readers (the recorder) first;
        # then the teardown gets the whole timing.stop_timeout, as after a stop request.
        for n in nodes:
            n.wait_acked(ACK_WAIT_S)
        stop.signum = None
        stop.set(DONE)
    return code

"""The followers of the drive (model, reference): publish what sample k needs when drive/state says k is due.

A follower subscribes to ``drive/state`` with keep-last 1 (:func:`~dc_servo_friction.nodes.messages.newest_qos`)
and runs on the wait-set executor (no unbounded event queue; :mod:`dc_servo_friction.nodes.process`).
When drive sample k arrives it publishes everything due up to k (:meth:`FollowerNode.publish_upto`):

* lock-step: at once, inside the callback;
* real time: ``timing.phase`` of a period later, off the loop's critical path (drive -> controller ->
  drive); a follower more than ``timing.follower_max_lag`` samples behind the drive sheds the oldest
  samples unpublished (:func:`shed_backlog`, counted as ``skipped_samples``).

A drive restart (stamps back to the start) is counted (``drive_restarts``) and handed to
:meth:`FollowerNode.restart`.
"""

from __future__ import annotations

import time
from typing import Any

from sensor_msgs.msg import JointState

from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import trajectory_of
from dc_servo_friction.core.timing import NS_PER_S, Gate, StampGate, sample_of
from dc_servo_friction.nodes.base import ServoNode
from dc_servo_friction.nodes.host import ONCE, SLEEP, Steps
from dc_servo_friction.nodes.messages import newest_qos
from dc_servo_friction.nodes.process import StopFlag


def shed_backlog(node: ServoNode, first: int, newest: int, max_lag: int | None) -> int:
    """First sample a real-time follower still publishes: at most ``max_lag`` behind ``newest``.

    ``first`` is the next sample it would publish; the samples it skips are counted as
    ``skipped_samples``. ``max_lag`` None (lock-step) sheds nothing.
    """
    if max_lag is None or newest - max_lag <= first:
        return first
    node.count("skipped_samples", newest - max_lag - first)
    return newest - max_lag


class FollowerNode(ServoNode):
    """Base of the model and reference nodes: the deferred-publish loop that follows ``drive/state``.

    Attributes:
        last_k: Newest accepted drive sample (-1 before the first).
        defer_ns: Real time: delay from a drive sample to the publish [ns] (0: lock-step, at once).
        max_lag: Real time: ``timing.follower_max_lag``; None in lock-step (nothing is shed).
        due: Monotonic time [ns] of the pending deferred publish, or None.
    """

    EXECUTOR = "waitset"

    def executor_kind(self) -> str:
        """Real time: the wait-set executor (bounded backlog). Lock-step: the EventsExecutor.

        A lock-step loop is flow-controlled (the drive waits for each answer), so no event queue can
        grow; there the wait-set executor's ``spin_once``, a few hundred microseconds of CPU per sample
        in each follower, would bound the run's periods per second on a small machine.
        """
        return "events" if self.timing.lockstep else self.EXECUTOR

    def __init__(self, name: str) -> None:
        """Read the follower timing and build the core objects (:meth:`build`)."""
        super().__init__(name)
        self.sub_state: Any = None
        self.last_k = -1
        self.follow_epoch()
        self._last_state_ns = time.monotonic_ns()
        realtime = not self.timing.lockstep
        self.defer_ns = int(self.timing.phase * self.config.control.dt_s * NS_PER_S) if realtime else 0
        self.max_lag = self.timing.follower_max_lag if realtime else None
        self.due: int | None = None
        self.build(self.config)

    def build(self, config: Config) -> None:
        """(Re)build from ``config``: period, reference samples and the drive/state stamp gate."""
        self.dt_s = config.control.dt_s
        self.traj = trajectory_of(config)
        self.gate = StampGate(self.dt_s, self.timing.stamp_tolerance)

    def defers_sets(self) -> bool:
        """A set waits for a sample boundary (nodes.livesets) while the real-time loop follows the drive."""
        return not self.timing.lockstep and self.last_k >= 0

    # ---- hooks ------------------------------------------------------------------------------
    def publish_upto(self, k: int) -> None:
        """Publish everything due once drive sample ``k`` is (subclasses)."""
        raise NotImplementedError

    def waiting_for(self) -> list[str]:
        """What the follower waits for before it subscribes to drive/state (empty: ready)."""
        return self.start_conditions()

    def joined(self, k: int) -> None:
        """The first drive sample accepted is ``k`` (0 unless this follower joined a running drive)."""

    def restart(self, k: int) -> str:
        """The drive restarted at sample ``k``: reset; return what was done (for the log)."""
        raise NotImplementedError

    def started(self) -> None:
        """Called once drive/state is subscribed, before the first sample."""

    def after_spin(self, now_ns: int) -> bool:
        """Called after every spin of the loop; True ends the loop."""
        return False

    # ---- drive/state ------------------------------------------------------------------------
    def _on_state(self, msg: JointState) -> None:
        accepted = self.accept_drive_state(msg, self.gate)
        if accepted is None:
            return
        stamp, verdict = accepted
        k = sample_of(stamp, self.dt_s)
        if self.last_k < 0:
            self.joined(k)
        if verdict is Gate.RESTART:
            self.count("drive_restarts")
            what = self.restart(k)
            self.get_logger().warning(f"drive restarted (stamp back to {stamp} ns): {what}")
        self.last_k = k
        self._last_state_ns = now = time.monotonic_ns()
        if self.defer_ns:
            # Real time: publish later, off the critical path (from the first sample not yet published).
            if self.due is None or verdict is Gate.RESTART:
                self.due = now + self.defer_ns
        else:
            self.publish_upto(k)

    def steps(self, stop: StopFlag) -> Steps:
        """Wait for the peers (:meth:`waiting_for`), then follow the drive until stopped."""
        last_log = 0
        while not stop and (what := self.waiting_for()):
            last_log = self.wait_log(what, last_log)
            yield ONCE, 0.05
        if stop:
            return 0
        self.sub_state = self.subscribe_joint_states("drive/state", self._on_state, newest_qos())
        self.started()
        while not stop:
            due = self.due
            if due is None:
                yield ONCE, 0.1
            elif (wait := due - time.monotonic_ns()) > 0:
                # A sleep, not a spin, until the deferred publish (a sample arriving meanwhile is taken right after it).
                yield SLEEP, wait / NS_PER_S
            now = time.monotonic_ns()
            due = self.due
            if due is not None and now >= due:
                self.due = None
                self.publish_upto(self.last_k)
                if not self.deferred:  # hosted beside a real-time drive: its chores do this (nodes.drive)
                    self.at_slot()  # a period of slack follows its samples
            if now - self._last_state_ns > self.timing.peer_log_period * NS_PER_S:
                self._last_state_ns = now
                self.get_logger().info(f"waiting for drive/state (newest sample {self.last_k})")
            self.live_sets.poll(now)
            self.maybe_publish_diagnostics(now)
            if self.after_spin(now):
                break
        return 0

"""The `reference` node: the core's reference trajectory on the ``reference`` topic.

It publishes (position theta_ref, velocity omega_ref) for every sample k of the run, stamped t_k,
aligned to the drive's stamps in both timing modes: when ``drive/state`` says sample k is due, every
not yet published sample up to k is published, so samples the drive skipped in real time are
still published. The exception is a reference node that itself falls more than
``timing.follower_max_lag`` samples behind in real time: it skips the oldest and counts them as
``skipped_samples``. Using the drive's stamps as the only time base avoids a second clock that could
drift against the drive's. The samples are core.reference.sample of the configuration, the very
values the controller and the offline engine use.

End of the reference ("done"): after its last sample (t = reference duration) the node logs
"reference done", waits (bounded) until its subscribers acknowledged everything, and exits 0
(``timing.exit_when_done``; otherwise it stays up). `dc-servo run` waits for exactly that exit.
Every second it prints ``progress <t_s>/<duration_s>`` on stdout for `dc-servo run`.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from rclpy.duration import Duration
from sensor_msgs.msg import JointState

from dc_servo_friction.core.params import Config
from dc_servo_friction.core.timing import NS_PER_S, Gate, StampGate, sample_of, stamp_ns
from dc_servo_friction.nodes.common import (
    ServoNode,
    StopFlag,
    joint_state,
    newest_qos,
    run_node,
    set_stamp,
    shed_backlog,
    trajectory_of,
    wait_log,
)


class ReferenceNode(ServoNode):
    """Publishes the reference samples as the drive reaches them; exits 0 after the last one."""

    EXECUTOR = "waitset"  # a follower: no unbounded event queue (nodes.common)

    def __init__(self) -> None:
        """Sample the reference and create the topics."""
        super().__init__("reference")
        self.qos = newest_qos()
        self.pub = self.data_publisher(JointState, "reference")
        self.sub_state: Any = None
        self._msg = joint_state()
        self.last_k = -1
        self._last_state_ns = time.monotonic_ns()
        realtime = self.timing("mode") == "realtime"
        self.defer_ns = int(self.timing("phase") * self.config.control.dt_s * NS_PER_S) if realtime else 0
        self.max_lag = int(self.timing("follower_max_lag")) if realtime else None
        self.due: tuple[int, int] | None = None
        self._build(self.config)

    def _build(self, config: Config) -> None:
        self.dt_s = config.control.dt_s
        self.traj = trajectory_of(config)
        self.n = len(self.traj)
        self.duration_s = float(self.traj.t[-1])
        self.gate = StampGate(self.dt_s, self.timing("stamp_tolerance"))
        self.next = 0  # next sample to publish
        self.done = False

    def apply_config(self, config: Config) -> None:
        """A new reference takes effect from the next sample on."""
        upto = self.next
        self._build(config)
        self.next = min(upto, self.n)

    def _on_state(self, msg: JointState) -> None:
        accepted = self.accept_drive_state(msg, self.gate)
        if accepted is None:
            return
        stamp, verdict = accepted
        k = sample_of(stamp, self.dt_s)
        if verdict is Gate.RESTART:
            self.next, self.done = 0, False
            self.count("drive_restarts")
            self.get_logger().warning(f"drive restarted (stamp back to {stamp} ns): reference from the start")
        self.last_k = k
        self._last_state_ns = now = time.monotonic_ns()
        if self.defer_ns:
            if self.due is None or verdict is Gate.RESTART:
                self.due = (k, now + self.defer_ns)  # realtime: publish later, off the critical path
        else:
            self._publish_upto(k)

    def _publish_upto(self, k: int) -> None:
        pos, vel, m = self.traj.position, self.traj.velocity, self._msg
        end = min(k, self.n - 1)
        self.next = shed_backlog(self, self.next, end, self.max_lag)  # overloaded: shed the oldest
        while self.next <= end:
            j = self.next
            set_stamp(m, stamp_ns(j, self.dt_s))
            m.position, m.velocity = [float(pos[j])], [float(vel[j])]
            self.pub.publish(m)
            self.next = j + 1
            self.samples += 1
        if self.next >= self.n and not self.done:
            self.done = True
            self.get_logger().info(f"reference done: {self.n} samples, {self.duration_s:g} s")

    def extra_values(self) -> dict[str, str]:
        """Progress for diagnostics."""
        return {"sample": str(self.next - 1), "samples_total": str(self.n), "done": str(self.done).lower()}

    def loop(self, executor: Any, stop: StopFlag) -> int:
        """Follow the drive; print progress; exit 0 after the last sample (see the module docstring)."""
        period = self.timing("peer_log_period")
        last_progress = 0
        last_log = 0
        while not stop and (what := self.unmatched_publishers()):
            last_log = wait_log(self, what, last_log, period)
            executor.spin_once(timeout_sec=0.05)
        self.sub_state = self.create_subscription(JointState, "drive/state", self._on_state, self.qos)
        while not stop:
            due = self.due
            executor.spin_once(timeout_sec=0.1 if due is None else max(0.0, (due[1] - time.monotonic_ns()) / NS_PER_S))
            now = time.monotonic_ns()
            due = self.due
            if due is not None and now >= due[1]:
                self.due = None
                self._publish_upto(self.last_k)
            if now - last_progress >= NS_PER_S:
                last_progress = now
                print(f"progress {max(self.next - 1, 0) * self.dt_s:.3f}/{self.duration_s:.3f}", flush=True)
            if self.last_k < 0:
                last_log = wait_log(self, ["the drive (drive/state)"], last_log, period)
            self.maybe_publish_diagnostics(now)
            if self.done and self.timing("exit_when_done"):
                print(f"progress {self.duration_s:.3f}/{self.duration_s:.3f}", flush=True)
                self.pub.wait_for_all_acked(Duration(seconds=2.0))
                break
        return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction reference`."""
    return run_node("reference", ReferenceNode, argv)


if __name__ == "__main__":
    sys.exit(main())

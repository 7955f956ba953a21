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

from rclpy.duration import Duration
from sensor_msgs.msg import JointState

from dc_servo_friction.core.params import Config
from dc_servo_friction.core.timing import NS_PER_S, stamp_ns
from dc_servo_friction.nodes.follower import FollowerNode, shed_backlog
from dc_servo_friction.nodes.messages import joint_state
from dc_servo_friction.nodes.process import run_node


class ReferenceNode(FollowerNode):
    """Publishes the reference samples as the drive reaches them; exits 0 after the last one."""

    def __init__(self) -> None:
        """Sample the reference and create the topics."""
        super().__init__("reference")
        self.pub = self.data_publisher(JointState, "reference")
        self._msg = joint_state()
        self._last_progress_ns = 0

    def build(self, config: Config) -> None:
        """The reference samples of ``config``, published from sample 0."""
        super().build(config)
        self.n = len(self.traj)
        self.duration_s = float(self.traj.t[-1])
        self.next = 0  # next sample to publish
        self.done = False

    def apply_config(self, config: Config) -> None:
        """A new reference takes effect from the next sample on."""
        upto = self.next
        self.build(config)
        self.next = min(upto, self.n)

    # ---- FollowerNode hooks -------------------------------------------------------------------
    def restart(self, k: int) -> str:
        """Publish the reference from the start again."""
        self.next, self.done = 0, False
        return "reference from the start"

    def publish_upto(self, k: int) -> None:
        """Every sample not yet published up to k (overloaded: the oldest shed)."""
        pos, vel, m = self.traj.position, self.traj.velocity, self._msg
        end = min(k, self.n - 1)
        self.next = shed_backlog(self, self.next, end, self.max_lag)
        while self.next <= end:
            j = self.next
            self.put_stamp(m, stamp_ns(j, self.dt_s))
            m.position, m.velocity = [float(pos[j])], [float(vel[j])]
            self.pub.publish(m)
            self.next = j + 1
            self.samples += 1
        if self.next >= self.n and not self.done:
            self.done = True
            self.get_logger().info(f"reference done: {self.n} samples, {self.duration_s:g} s")

    def after_spin(self, now_ns: int) -> bool:
        """Print progress every second; after the last sample wait for the acknowledgements and end."""
        if now_ns - self._last_progress_ns >= NS_PER_S:
            self._last_progress_ns = now_ns
            print(f"progress {max(self.next - 1, 0) * self.dt_s:.3f}/{self.duration_s:.3f}", flush=True)
        if self.done and self.timing.exit_when_done:
            print(f"progress {self.duration_s:.3f}/{self.duration_s:.3f}", flush=True)
            self.pub.wait_for_all_acked(Duration(seconds=2.0))
            return True
        return False

    def extra_values(self) -> dict[str, str]:
        """Progress for diagnostics."""
        return {"sample": str(self.next - 1), "samples_total": str(self.n), "done": str(self.done).lower()}


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction reference`."""
    return run_node("reference", ReferenceNode, argv)


if __name__ == "__main__":
    sys.exit(main())

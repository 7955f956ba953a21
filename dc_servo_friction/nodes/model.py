"""The `model` node: the no-load loop of Fig. 1, upper half (core.noload.NoLoadLoop), on ROS topics.

The no-load loop depends on the reference only (T_load = 0, its own controller, the same
one-period delay), so its sample j is a deterministic function of j. The node keeps it off the
critical path by running ``timing.model_lead`` samples ahead: when ``drive/state`` says sample k
is due, it computes and publishes samples up to k + lead on ``model/state`` (theta_0, omega_0,
effort i_A0) and ``model/command`` (effort u_A0), all stamped with their own sample time. The
controller therefore finds model sample k before drive sample k arrives and never waits for it;
samples 0..lead are published as soon as the node is ready, before the drive's sample 0. In real
time the publishing happens ``timing.phase`` of a period after the drive's sample, off the
critical path (drive -> controller -> drive). It takes only the newest drive sample (keep-last 1,
nodes.common). A model that cannot keep up in real time (an overloaded machine) publishes at most
``timing.follower_max_lag`` samples behind the drive: older samples are computed but not published,
counted as ``skipped_samples`` in diagnostics, and show as missing samples in the recorder.

A model started late, or restarted, replays samples 0..k-1 unpublished (microseconds each) and
then publishes from k on, so its samples are always those of a model that ran from sample 0. A
drive restart (stamps back to the start) resets it. A runtime parameter change replays the loop
from sample 0 with the new values (the model is a function of the configuration and the sample).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from sensor_msgs.msg import JointState

from dc_servo_friction.core.engine import gain_for
from dc_servo_friction.core.noload import NoLoadLoop
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.timing import NS_PER_S, Gate, StampGate, sample_of, stamp_ns
from dc_servo_friction.nodes.common import (
    ServoNode,
    StopFlag,
    joint_state,
    newest_qos,
    reference_at,
    run_node,
    set_stamp,
    shed_backlog,
    trajectory_of,
    wait_log,
)


class ModelNode(ServoNode):
    """NoLoadLoop publishing model/state and model/command one or more samples ahead of the drive."""

    EXECUTOR = "waitset"  # a follower: no unbounded event queue (nodes.common)

    def __init__(self) -> None:
        """Build the no-load loop from the parameters and create the topics."""
        super().__init__("model")
        self.qos = newest_qos()
        self.pub_state = self.data_publisher(JointState, "model/state")
        self.pub_cmd = self.data_publisher(JointState, "model/command")
        self.sub_state: Any = None
        self._state_msg = joint_state()
        self._cmd_msg = joint_state()
        self.lead = int(self.timing("model_lead"))
        realtime = self.timing("mode") == "realtime"
        self.defer_ns = int(self.timing("phase") * self.config.control.dt_s * NS_PER_S) if realtime else 0
        self.max_lag = int(self.timing("follower_max_lag")) if realtime else None
        self.due: tuple[int, int] | None = None
        self.last_k = -1
        self._last_state_ns = time.monotonic_ns()
        self._build(self.config)

    def _build(self, config: Config) -> None:
        self.dt_s = config.control.dt_s
        self.loop_model = NoLoadLoop(config, gain_for(config).kp)
        self.traj = trajectory_of(config)
        self.gate = StampGate(self.dt_s, self.timing("stamp_tolerance"))
        self.next = 0  # next model sample to compute
        self.publish_floor = -1  # first sample to publish (set by the first drive sample)

    def check_values(self, values: Any) -> None:
        """A runtime change must also give a valid gain schedule."""
        gain_for(Config.from_values(values))

    def apply_config(self, config: Config) -> None:
        """Replay the no-load loop from sample 0 with the new values (see the module docstring)."""
        upto = self.next
        self._build(config)
        self.publish_floor = upto
        self._advance(upto - 1)

    def _advance(self, target: int) -> None:
        """Compute model samples up to ``target``; publish those >= ``self.publish_floor``.

        In real time at most ``lead + follower_max_lag`` samples below ``target`` are published: an
        overloaded model computes the older ones unpublished and counts them (``skipped_samples``).
        """
        first = max(self.next, self.publish_floor)
        self.publish_floor = max(self.publish_floor, shed_backlog(self, first, target - self.lead, self.max_lag))
        publish_from = self.publish_floor
        loop, traj, dt = self.loop_model, self.traj, self.dt_s
        while self.next <= target:
            j = self.next
            step = loop.step(reference_at(traj, j)[0])
            self.next = j + 1
            if j < publish_from:
                continue
            s = step.state
            stamp = stamp_ns(j, dt)
            m = self._state_msg
            set_stamp(m, stamp)
            m.position, m.velocity, m.effort = [s.theta], [s.omega], [s.current]
            self.pub_state.publish(m)
            c = self._cmd_msg
            set_stamp(c, stamp)
            c.effort = [step.voltage]
            self.pub_cmd.publish(c)
            self.samples += 1

    def _on_state(self, msg: JointState) -> None:
        accepted = self.accept_drive_state(msg, self.gate)
        if accepted is None:
            return
        stamp, verdict = accepted
        k = sample_of(stamp, self.dt_s)
        if self.last_k < 0 and k >= self.next:
            self.publish_floor = k  # joined a running drive: replay 0..k-1 unpublished, publish from k on
        if verdict is Gate.RESTART:
            self.loop_model.reset()
            self.next = 0
            self.publish_floor = k
            self.count("drive_restarts")
            self.get_logger().warning(f"drive restarted (stamp back to {stamp} ns): no-load loop reset")
        self.last_k = k
        self._last_state_ns = now = time.monotonic_ns()
        if self.defer_ns:
            # Realtime: publish later, off the critical path (from the first sample not yet published).
            if self.due is None or verdict is Gate.RESTART:
                self.due = (k, now + self.defer_ns)
        else:
            self._advance(k + self.lead)

    def extra_values(self) -> dict[str, str]:
        """Progress for diagnostics."""
        return {"sample": str(self.last_k), "model_ahead_to": str(self.next - 1), "lead": str(self.lead)}

    def loop(self, executor: Any, stop: StopFlag) -> int:
        """Wait for the controller if it needs the model, then follow the drive until stopped."""
        needs_subscriber = self.config.compensation.mode == "model_following"
        last_log = 0
        period = self.timing("peer_log_period")
        while not stop:
            what = self.unmatched_publishers()
            if needs_subscriber and self.pub_state.get_subscription_count() < 1:
                what.append("the controller (a model/state subscriber)")
            if not what:
                break
            last_log = wait_log(self, what, last_log, period)
            executor.spin_once(timeout_sec=0.05)
        if stop:
            return 0
        self.sub_state = self.create_subscription(JointState, "drive/state", self._on_state, self.qos)
        # A run starts at sample 0: publish 0..lead now, before the drive's first sample asks for them.
        self.publish_floor = 0
        self._advance(self.lead)
        while not stop:
            due = self.due
            executor.spin_once(timeout_sec=0.1 if due is None else max(0.0, (due[1] - time.monotonic_ns()) / NS_PER_S))
            now = time.monotonic_ns()
            due = self.due
            if due is not None and now >= due[1]:
                self.due = None
                self._advance(self.last_k + self.lead)
            if now - self._last_state_ns > period * NS_PER_S:
                self._last_state_ns = now
                self.get_logger().info(f"waiting for drive/state (newest sample {self.last_k})")
            self.maybe_publish_diagnostics(now)
        return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction model`."""
    return run_node("model", ModelNode, argv)


if __name__ == "__main__":
    sys.exit(main())

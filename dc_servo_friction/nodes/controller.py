"""The `controller` node: core.controller.PositionController on ROS topics.

P with gain scheduling -> H_R -> H_inv (eqs. 6, 7, 11) plus the compensation u_comp = u_hat_A - u_A0
of eqs. 9-10, all in the core.

For every ``drive/state`` sample k it computes r_k from the core reference (the same samples as
the offline engine and the reference node, so the loop never waits for the reference node), calls
the core once, and publishes ``drive/command`` (effort u_A, stamp = t_k, the sample it answers)
at once, then ``controller/compensation`` (effort u_comp, position = tracking error).

* ``model_following`` needs the no-load model's (omega_0, i_A0) of the same sample, matched by
  stamp from ``model/state``. The model runs ``timing.model_lead`` samples ahead, so it is there
  before the drive's sample. In real time a missing sample passes None: the core then fades u_comp
  out (time constant core.controller.FALLBACK_TAU_S = 50 ms, so the voltage changes by at most
  |u_comp| dt / 50 ms per period: 2 % of |u_comp| at 1 kHz) and the fallback is reported. In
  lock-step the controller waits for the model sample (determinism) up to ``timing.model_timeout``,
  then falls back in the same way.
* A drive restart (stamps back to the first samples) resets the controller: no stale filter state.
* Inputs with non-finite values, wrong arrays or joint name, or stamps from the past / far future
  are dropped and counted (core.timing.StampGate).
* Before subscribing to ``drive/state`` the node waits until its command has a subscriber (the
  drive) and, in model_following, until ``model/state`` has a publisher, so no sample is answered
  into the void.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import Any

from sensor_msgs.msg import JointState

from dc_servo_friction.contract import JOINT_STATE_FIELDS
from dc_servo_friction.core.controller import PositionController
from dc_servo_friction.core.engine import gain_for
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import reference_at, trajectory_of
from dc_servo_friction.core.timing import NS_PER_S, Gate, StampGate, sample_of
from dc_servo_friction.nodes.base import ServoNode
from dc_servo_friction.nodes.messages import check_joint_state, data_qos, joint_state, set_stamp, stamp_of
from dc_servo_friction.nodes.process import StopFlag, run_node, spin_batch

#: (omega_0 [rad/s], i_A0 [A]) of one model sample, or None.
Model = tuple[float, float] | None
#: Poll periods [ns] while waiting for the peers, and while answering the drive.
_WAIT_POLL_NS = 50_000_000
_RUN_POLL_NS = 10_000_000


class ControllerNode(ServoNode):
    """PositionController between drive/state (+ model/state) and drive/command."""

    def __init__(self) -> None:
        """Build the core controller from the parameters and create the topics."""
        super().__init__("controller")
        self.qos = data_qos()
        self.lockstep = self.timing.lockstep
        self.pub_cmd = self.data_publisher(JointState, "drive/command")
        self.pub_comp = self.data_publisher(JointState, "controller/compensation")
        self.sub_state: Any = None
        self.sub_model: Any = None
        self._cmd_msg = joint_state()
        self._comp_msg = joint_state()
        self.model_samples: dict[int, tuple[float, float]] = {}
        self.pending: deque[tuple[int, int, float, float, float, int]] = deque()
        self.fallback = False
        self.last_k = -1
        self._last_state_ns = time.monotonic_ns()
        self._wake_ns = 0
        self._wait_log_ns = 0
        self._build(self.config)
        self.get_logger().info(f"{self.ctrl.mode}: {self.decision.describe()}")

    def _build(self, config: Config) -> None:
        self.dt_s = config.control.dt_s
        self.decision = gain_for(config)
        self.ctrl = PositionController(config, self.decision.kp)
        self.traj = trajectory_of(config)
        self.uses_model = self.ctrl.mode == "model_following"
        self.gate = StampGate(self.dt_s, self.timing.stamp_tolerance)
        self._model_timeout_ns = int(self.timing.model_timeout * NS_PER_S)
        if self.uses_model and self.sub_model is None:
            self.sub_model = self.create_subscription(JointState, "model/state", self._on_model, self.qos)

    def check_values(self, values: Any) -> None:
        """A runtime change must also give a valid gain schedule (policy refuse raises)."""
        gain_for(Config.from_values(values))

    def apply_config(self, config: Config) -> None:
        """Rebuild the controller (filters restart at rest; documented) on a parameter change."""
        self._build(config)
        self.get_logger().info(f"controller rebuilt: {self.ctrl.mode}: {self.decision.describe()}")

    # ---- inputs -----------------------------------------------------------------------------
    def _on_model(self, msg: JointState) -> None:
        reason = check_joint_state(msg, JOINT_STATE_FIELDS)
        if reason is not None:
            self.reject("model/state", reason)
            return
        stamp = stamp_of(msg)
        k = sample_of(stamp, self.dt_s)
        if stamp < 0 or (self.last_k >= 0 and (k - self.last_k) * self.dt_s > self.timing.stamp_tolerance):
            self.reject("model/state", f"future: stamp {stamp} ns too far from the drive's sample {self.last_k}")
            return
        if k <= self.last_k and not self.pending:
            return  # older than the drive's newest sample: no longer needed (not an error)
        self.model_samples[k] = (float(msg.velocity[0]), float(msg.effort[0]))
        if self.pending:
            self._drain_pending(time.monotonic_ns())

    def _on_state(self, msg: JointState) -> None:
        t_recv = time.monotonic_ns()
        accepted = self.accept_drive_state(msg, self.gate)
        if accepted is None:
            return
        stamp, verdict = accepted
        if verdict is Gate.RESTART:
            self.ctrl.reset()
            self.model_samples.clear()
            self.pending.clear()
            self.count("drive_restarts")
            self.get_logger().warning(f"drive restarted (stamp back to {stamp} ns): controller reset")
        k = sample_of(stamp, self.dt_s)
        self.last_k = k
        self._last_state_ns = t_recv
        th, w, i = float(msg.position[0]), float(msg.velocity[0]), float(msg.effort[0])
        if self.uses_model and self.lockstep:
            self.pending.append((k, stamp, th, w, i, t_recv))
            self._drain_pending(t_recv)
            return
        self._compute(k, stamp, (th, w, i), t_recv, self.model_samples.pop(k, None) if self.uses_model else None)

    def _drain_pending(self, now: int) -> None:
        """Answer the queued lock-step samples whose model sample arrived or timed out, in order."""
        while self.pending:
            k, stamp, th, w, i, t_recv = self.pending[0]
            model = self.model_samples.pop(k, None)
            if model is None and now - t_recv <= self._model_timeout_ns:
                return
            self.pending.popleft()
            self._compute(k, stamp, (th, w, i), t_recv, model)

    def _compute(self, k: int, stamp: int, sample: tuple[float, float, float], t_recv: int, model: Model) -> None:
        """Answer drive sample k: one core step, then drive/command at once, then controller/compensation."""
        th, w, i = sample
        r, _ = reference_at(self.traj, k)
        out = self.ctrl.step(r, th, w, i, *model) if model is not None else self.ctrl.step(r, th, w, i)
        m = self._cmd_msg
        set_stamp(m, stamp)
        m.effort = [out.voltage]
        self.pub_cmd.publish(m)
        self.stat("compute_latency").add((time.monotonic_ns() - t_recv) / NS_PER_S)
        c = self._comp_msg
        set_stamp(c, stamp)
        c.position, c.effort = [out.error], [out.u_comp]
        self.pub_comp.publish(c)
        self.samples += 1
        if self.uses_model:
            for old in [j for j in self.model_samples if j <= k]:
                del self.model_samples[old]
            if out.fallback:
                self.count("model_fallback")
            if out.fallback != self.fallback:
                self.fallback = out.fallback
                if out.fallback:
                    self.get_logger().warning(f"no model/state for sample {k}: u_comp fades out (fallback)")
                else:
                    self.get_logger().info(f"model/state back at sample {k}")

    # ---- diagnostics ------------------------------------------------------------------------
    def status(self) -> tuple[int, str]:
        """WARN while the model_following fallback is active."""
        if self.fallback:
            return 1, "model/state missing: compensation fading out"
        return 0, "running"

    def extra_values(self) -> dict[str, str]:
        """Gain and mode for diagnostics."""
        return {
            "mode": self.timing.mode,
            "compensation": self.ctrl.mode,
            "kp_v_per_rad": f"{self.decision.kp:.6g}",
            "sample": str(self.last_k),
        }

    # ---- loop -------------------------------------------------------------------------------
    def poll(self, now_ns: int) -> bool:
        """Wait for the drive (and the model), then subscribe; then the lock-step model timeout and logs."""
        if self.sub_state is None:
            self._wake_ns = now_ns + _WAIT_POLL_NS
            what = []
            if self.pub_cmd.get_subscription_count() < 1:
                what.append("the drive (a drive/command subscriber)")
            if self.uses_model and self.sub_model is not None and self.sub_model.get_publisher_count() < 1:
                what.append("the model (a model/state publisher)")
            what += self.unmatched_publishers()
            if what:
                self._wait_log_ns = self.wait_log(what, self._wait_log_ns)
            else:
                self.sub_state = self.create_subscription(JointState, "drive/state", self._on_state, self.qos)
            return False
        self._wake_ns = now_ns + _RUN_POLL_NS
        if self.pending and now_ns - self.pending[0][5] > self._model_timeout_ns:
            self._drain_pending(now_ns)
        if now_ns - self._last_state_ns > self.timing.peer_log_period * NS_PER_S:
            self._last_state_ns = now_ns
            self.get_logger().info(f"waiting for drive/state (newest sample {self.last_k})")
        self.maybe_publish_diagnostics(now_ns)
        return False

    def wake_ns(self) -> int:
        """The next check of :meth:`poll`."""
        return self._wake_ns

    def loop(self, executor: Any, stop: StopFlag) -> int:
        """Wait for the drive (and the model), then answer every drive sample until stopped."""
        while not stop:
            if self.sub_state is None:
                executor.spin_once(timeout_sec=_WAIT_POLL_NS / NS_PER_S)
            else:
                spin_batch(executor, _RUN_POLL_NS / NS_PER_S)  # the callbacks of 10 ms in one call
            self.poll(time.monotonic_ns())
        return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction controller`."""
    return run_node("controller", ControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())

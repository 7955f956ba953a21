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
* Lock-step start in any order: a sample offered again (the drive re-offers an unanswered one) is
  answered again with the same command; a fresh controller starts from sample 0 (a later first
  sample is dropped for :data:`JOIN_S` while the drive re-offers 0).
* The compensation works on the voltage the drive reports it applied over the period that ended at
  the sample (second effort entry of ``drive/state``), so a drive at 0 V (safe state, blocked) never
  winds it up. After a gap in the samples it answers that outlasted ``timing.command_timeout`` (the
  controller stalled: the drive went to the safe state meanwhile) the core resumes from the present
  sample (filters restarted in their steady state for it; counted as ``resumes``), so the first
  command after the gap is the control law of the present error (core.resume.resumes_after).
* Inputs with non-finite values, wrong arrays or joint name, or stamps from the past / far future
  are dropped and counted (core.timing.StampGate).
* Before subscribing to ``drive/state`` the node waits until its command has a subscriber (the
  drive) and, in model_following, until ``model/state`` has a publisher, so no sample is answered
  into the void.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections import deque
from typing import Any

from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import qos_profile_parameter_events
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import JOINT_STATE_FIELDS
from dc_servo_friction.core.controller import PositionController
from dc_servo_friction.core.engine import gain_for
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import reference_at, trajectory_of
from dc_servo_friction.core.resume import resumes_after
from dc_servo_friction.core.schedule import GainDecision, without_gain_choice
from dc_servo_friction.core.schema import ConfigError
from dc_servo_friction.core.switch import SWITCH_LEAD_S, switch_sample
from dc_servo_friction.core.timing import NS_PER_S, Gate, StampGate, sample_of
from dc_servo_friction.nodes.base import ServoNode
from dc_servo_friction.nodes.host import BATCH, ONCE, Steps
from dc_servo_friction.nodes.livesets import CheckSpec
from dc_servo_friction.nodes.messages import check_joint_state, data_qos, joint_state, stamp_of, state_qos, time_ns
from dc_servo_friction.nodes.offloop import Job, accepted_for, off_loop, plan_check, warm_up
from dc_servo_friction.nodes.process import StopFlag, run_node

#: Lock-step: how long [s] a fresh controller waits for sample 0 before it answers a later first sample.
JOIN_S = 2.0
#: (omega_0 [rad/s], i_A0 [A]) of one model sample, or None.
Model = tuple[float, float] | None
#: A change's gain decision and core controller.
Prepared = tuple[GainDecision, PositionController]
#: What the check of a change keeps: (long lead, prepared off the loop, its preparation or None).
Kept = tuple[bool, bool, Prepared | None]


def prepare(config: Config) -> Prepared:
    """The gain decision and the core controller of ``config``; refused as at start-up (also off the loop).

    Raises:
        ConfigError: The gain schedule is refused, or the controller rejects the gain (e.g. a
            plant so slow that the margins leave no positive gain).
    """
    decision = gain_for(config)
    try:
        return decision, PositionController.guarded(config, decision)
    except ValueError as exc:
        msg = f"{exc} ({decision.describe()})"
        raise ConfigError(msg) from None


def check_change(
    config: Config, base: Config | None, built_from: Config | None, running: bool, lockstep: bool
) -> Kept:
    """A runtime change must give a valid gain schedule and controller, as at start-up.

    In a running real-time loop the change is prepared off the loop where that cannot refuse it
    (nodes.offloop.plan_check); otherwise here, and a failing check refuses the set.

    Returns:
        (it takes the long lead, it is prepared off the loop, its decision and core: None if prepared
        off the loop or if ``config`` is the running one's).
    """
    lead, off = plan_check(config, base, running=running, lockstep=lockstep)
    return lead, off, None if off or config == built_from else prepare(config)


def _loop_of(config: Config) -> Config:
    """``config`` without the gain choice (core.schedule.GAIN_CHOICE_FIELDS): equal for equal loops."""
    return dataclasses.replace(config, control=without_gain_choice(config.control))


class ControllerNode(ServoNode):
    """PositionController between drive/state (+ model/state) and drive/command."""

    def __init__(self) -> None:
        """Build the core controller from the parameters and create the topics."""
        super().__init__("controller")
        self.lockstep = self.timing.lockstep
        self.pub_cmd = self.data_publisher(JointState, "drive/command")
        self.pub_comp = self.data_publisher(JointState, "controller/compensation")
        self.follow_epoch()
        self.create_subscription(
            ParameterEvent, "/parameter_events", self._on_parameter_event, qos_profile_parameter_events
        )
        self.sub_state: Any = None
        self.sub_model: Any = None
        self._cmd_msg = joint_state()
        self._comp_msg = joint_state()
        self.model_samples: dict[int, tuple[float, float]] = {}
        self.pending: deque[tuple[int, int, tuple[float, float, float, float | None], int]] = deque()
        self.fallback = False
        self.last_k = -1
        self._first_drop_ns: int | None = None
        self._prepared: tuple[Config, GainDecision, PositionController] | None = None
        self._built_from: Config | None = None
        #: An accepted change, the sample it applies from (core.switch), whether it takes the long lead, and
        #: its preparation off the loop (nodes.offloop; None: done in the set), until that sample.
        self._staged: tuple[Config, int, bool, Job[Prepared] | None] | None = None
        #: The change check_values accepted last: (config, it takes the long lead, its preparation or None).
        self._checked: tuple[Config, bool, Job[Prepared] | None] | None = None
        self._late_from: int | None = None  # the staged change's sample, passed before its check was done
        self.stepped_k = -1  # newest sample the core stepped on (a gap after it: resume)
        self._last_state_ns = time.monotonic_ns()
        self._build(self.config)
        self.get_logger().info(f"{self.ctrl.mode}: {self.decision.describe()}")

    def _build(self, config: Config) -> bool:
        """Build the core controller for ``config``; False if the running one was kept (same loop and gain)."""
        self.dt_s = config.control.dt_s
        prepared = self._prepared
        if prepared is not None and prepared[0] == config:
            decision, ctrl = prepared[1], prepared[2]  # computed once, by check_values
        else:
            decision, ctrl = prepare(config)
        self._prepared = None
        built = self._built_from
        # Only the gain choice changed, and the gain it gives did not (e.g. still clamped to the margin
        # limit): the running controller is the same one, and its filter states stay.
        keep = built is not None and decision.kp == self.decision.kp and _loop_of(built) == _loop_of(config)
        self.decision: GainDecision = decision
        if not keep:
            self.ctrl: PositionController = ctrl
        self._built_from = config
        self.traj = trajectory_of(config)
        self.uses_model = self.ctrl.mode == "model_following"
        self.gate = StampGate(self.dt_s, self.timing.stamp_tolerance)
        self._model_timeout_ns = int(self.timing.model_timeout * NS_PER_S)
        self._command_timeout_s = float(self.timing.command_timeout)
        if self.uses_model and self.sub_model is None:
            self.sub_model = self.subscribe_joint_states("model/state", self._on_model, data_qos())
        if not self.defers_sets():  # built here, not by the worker: its caches learn this loop
            warm_up(config)
        return not keep

    def defers_sets(self) -> bool:
        """A set waits for a sample boundary (nodes.livesets) while the real-time loop runs."""
        return not self.lockstep and self.stepped_k >= 0

    def check_spec(self) -> CheckSpec:
        """:func:`check_change` from the staged (else the running) loop, as at start-up (kept for the apply)."""
        base = self._staged[0] if self._staged is not None else self._built_from
        return check_change, (base, self._built_from, self.stepped_k >= 0, self.lockstep)

    def keep_check(self, config: Config, kept: Kept) -> None:
        """Keep the check's decision for :meth:`apply_config`; a change prepared off the loop starts there."""
        lead, off, prepared = kept
        if off:
            self._checked = (config, True, off_loop(prepare, config))
            return
        # None: no experiment key changed (e.g. timing.*): the running core stays
        self._prepared = (config, self.decision, self.ctrl) if prepared is None else (config, *prepared)
        self._checked = (config, lead, None)

    def apply_config(self, config: Config) -> None:
        """Rebuild the controller for a parameter change, from the change's sample (core.switch) on.

        Before the first drive sample at once. The filters restart at rest, unless only the gain
        choice changed and the gain did not: then the controller and its state are kept.
        """
        checked, job = accepted_for(self._checked, config)
        self._checked = None
        if self.stepped_k < 0:
            self._switch(config, None, job)
            return
        # The sample of the clock now; its /parameter_events message, a few microseconds older, gives the
        # sample the model takes, and replaces this one when it comes back (_on_parameter_event).
        self._staged = (config, self._switch_sample(self.get_clock().now().nanoseconds, checked), checked, job)
        self._late_from = None

    def read_ahead(self) -> None:
        """The staged change's preparation is read (unpickled: about a millisecond) at a slot, not at the switch."""
        if self._staged is not None and self._staged[3] is not None:
            self._staged[3].done()

    def _switch_sample(self, change_ns: int, checked: bool) -> int:
        change = None if self.epoch_ns is None else change_ns - self.epoch_ns
        return switch_sample(change, self.stepped_k, self.dt_s, checked=checked)

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        """This node's own change, back from /parameter_events: apply it from the sample its stamp gives."""
        staged = self._staged
        if staged is not None and event.node == self.get_fully_qualified_name():
            self._staged = (staged[0], self._switch_sample(time_ns(event.stamp), staged[2]), staged[2], staged[3])

    def _take_staged(self, k: int) -> None:
        """At or past the staged change's sample: switch, or (its check not done yet) wait and say so once."""
        assert self._staged is not None
        config, at, _, job = self._staged
        if job is not None and not job.done():
            if self._late_from is None:
                self._late_from = at
                self.note_later(
                    f"the whole-loop check of the change is not done by sample {at} "
                    f"({SWITCH_LEAD_S:g} s after the set): the change applies once it is"
                )
            return
        self._staged = None
        if self._late_from is not None:
            self.get_logger().warning(f"the change applies late, from sample {k} instead of {self._late_from}")
            self._late_from = None
        self._switch(config, k, job)

    def _switch(self, config: Config, k: int | None, job: Job[Prepared] | None = None) -> None:
        if job is not None:
            try:
                self._prepared = (config, *job.result())
            except Exception as exc:  # refused or failed off the loop: the loop must run on, as a set refused
                self.get_logger().error(f"the change cannot be applied, the previous loop runs on: {exc}")
                return
        at = "" if k is None else f" from sample {k}"
        rebuilt = self._build(config)
        what = f"controller rebuilt{at}: {self.ctrl.mode}" if rebuilt else f"gain unchanged, controller state kept{at}"
        decision = self.decision
        self.note_later(lambda: f"{what}: {decision.describe()}")  # described when logged, off the switch

    # ---- inputs -----------------------------------------------------------------------------
    def _on_model(self, msg: JointState) -> None:
        reason = check_joint_state(msg, JOINT_STATE_FIELDS)
        if reason is not None:
            self.reject("model/state", reason)
            return
        stamp = self.sample_stamp(msg)
        if stamp is None:
            return  # no epoch yet: no drive sample was accepted either
        k = sample_of(stamp, self.dt_s)
        if stamp < 0 or (self.last_k >= 0 and (k - self.last_k) * self.dt_s > self.timing.stamp_tolerance):
            self.reject("model/state", f"future: stamp {stamp} ns too far from the drive's sample {self.last_k}")
            return
        if k <= self.last_k and not self.pending:
            return  # older than the drive's newest sample: no longer needed (not an error)
        self.model_samples[k] = (float(msg.velocity[0]), float(msg.effort[0]))
        if self.pending:
            self._drain_pending(time.monotonic_ns())

    def on_duplicate(self, stamp: int) -> None:
        """A re-offered drive sample that was answered already: answer it again (the answer may be the lost part)."""
        if self.samples > 0 and self.sample_stamp(self._cmd_msg) == stamp:
            self.pub_cmd.publish(self._cmd_msg)
            self.count("answered_again")

    def _waits_for_sample_0(self, msg: JointState, now: int) -> bool:
        """Lock-step: drop a first sample other than 0 for :data:`JOIN_S` (the drive re-offers 0 meanwhile).

        A reader that matched between the drive's samples 0 and 1 gets 1 first; answering it would
        start the loop from the wrong sample. Past :data:`JOIN_S` the drive is taken to be running
        already (this controller was restarted) and the sample is answered.
        """
        if not self.lockstep or self.last_k >= 0 or check_joint_state(msg, JOINT_STATE_FIELDS) is not None:
            return False
        k = sample_of(stamp_of(msg), self.dt_s)  # lock-step: the epoch is 0
        if k <= 0:
            return False
        if self._first_drop_ns is None:
            self._first_drop_ns = now
        if now - self._first_drop_ns < JOIN_S * NS_PER_S:
            self.count("waiting_for_sample_0")
            return True
        self.get_logger().warning(f"joined a running lock-step drive at sample {k}: this run will not equal offline")
        return False

    def _on_state(self, msg: JointState) -> None:
        t_recv = time.monotonic_ns()
        if self._waits_for_sample_0(msg, t_recv):
            return
        accepted = self.accept_drive_state(msg, self.gate)
        if accepted is None:
            return
        stamp, verdict = accepted
        if verdict is Gate.RESTART:
            if self._staged is not None:  # its sample was the old run's: apply it now
                config, _, _, job = self._staged
                self._staged = None
                self._switch(config, None, job)
            self.ctrl.reset()
            self.model_samples.clear()
            self.pending.clear()
            self.stepped_k = -1
            self.count("drive_restarts")
            self.get_logger().warning(f"drive restarted (stamp back to {stamp} ns): controller reset")
        k = sample_of(stamp, self.dt_s)
        self.last_k = k
        self._last_state_ns = t_recv
        effort = msg.effort
        applied = float(effort[1]) if len(effort) > 1 else None
        sample = (float(msg.position[0]), float(msg.velocity[0]), float(effort[0]), applied)
        if self.uses_model and self.lockstep:
            self.pending.append((k, stamp, sample, t_recv))
            self._drain_pending(t_recv)
            return
        self._compute(k, stamp, sample, t_recv, self.model_samples.pop(k, None) if self.uses_model else None)

    def _drain_pending(self, now: int) -> None:
        """Answer the queued lock-step samples whose model sample arrived or timed out, in order."""
        while self.pending:
            k, stamp, sample, t_recv = self.pending[0]
            model = self.model_samples.pop(k, None)
            if model is None and now - t_recv <= self._model_timeout_ns:
                return
            self.pending.popleft()
            self._compute(k, stamp, sample, t_recv, model)

    def _compute(
        self, k: int, stamp: int, sample: tuple[float, float, float, float | None], t_recv: int, model: Model
    ) -> None:
        """Answer drive sample k: one core step, then drive/command at once, then controller/compensation."""
        staged = self._staged
        if staged is not None and k >= staged[1]:
            self._take_staged(k)
        th, w, i, applied = sample
        r, _ = reference_at(self.traj, k)
        mw, mi = model if model is not None else (None, None)
        if k > self.stepped_k + 1:  # not taken: before this controller began, skipped by the drive, or replaced
            self.count("gap_samples", k - self.stepped_k - 1)
        if resumes_after(self.stepped_k, k, self.dt_s, self._command_timeout_s):
            self.ctrl.resume(r, th, w, i, applied, mw, mi)
            self.count("resumes")
            self.get_logger().warning(
                f"resumed at sample {k} after a gap of {k - self.stepped_k - 1} samples: filters restarted"
            )
        self.stepped_k = k
        out = self.ctrl.step(r, th, w, i, mw, mi, applied=applied)
        m = self._cmd_msg
        self.put_stamp(m, stamp)
        m.effort = [out.voltage]
        self.pub_cmd.publish(m)
        self.stat("compute_latency").add((time.monotonic_ns() - t_recv) / NS_PER_S)
        c = self._comp_msg
        self.put_stamp(c, stamp)
        c.position, c.effort = [out.error], [out.u_comp]
        self.pub_comp.publish(c)
        self.samples += 1
        self.at_slot()  # the answer is out, the next sample is a period away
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
    def steps(self, stop: StopFlag) -> Steps:
        """Wait for the drive (and the model), then answer every drive sample until stopped."""
        last_log = 0
        period = self.timing.peer_log_period
        while not stop:
            what = []
            if self.pub_cmd.get_subscription_count() < 1:
                what.append("the drive (a drive/command subscriber)")
            if self.uses_model and self.sub_model is not None and self.sub_model.get_publisher_count() < 1:
                what.append("the model (a model/state publisher)")
            what += self.start_conditions()
            if not what:
                break
            last_log = self.wait_log(what, last_log)
            yield ONCE, 0.05
        if stop:
            return 0
        self.sub_state = self.subscribe_joint_states("drive/state", self._on_state, state_qos())
        while not stop:
            yield BATCH, 0.01  # the callbacks of 10 ms in one call; the checks below every 10 ms
            now = time.monotonic_ns()
            if self.pending and now - self.pending[0][3] > self._model_timeout_ns:
                self._drain_pending(now)
            if now - self._last_state_ns > period * NS_PER_S:
                self._last_state_ns = now
                self.get_logger().info(f"waiting for drive/state (newest sample {self.last_k})")
            self.live_sets.poll(now)
            self.maybe_publish_diagnostics(now)
        return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction controller`."""
    return run_node("controller", ControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())

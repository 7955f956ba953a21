"""The `drive` node: the simulated DC drive with LuGre friction (core.drive.DcDrive) on ROS topics.

Sample k (sample time t_k = k dt, stamped epoch + t_k) is published on ``drive/state`` at t_k, with
the voltage the plant applied over [t_k-1, t_k] as its second effort entry
(contract.DRIVE_STATE_EFFORT); the plant then integrates [t_k, t_k+1] with the command answering
sample k-1 held (core.engine's one period of computation delay; the command latch is
core.timing.CommandLatch). ``drive/friction`` carries the mean friction torque over that period
(the simulated truth, for analysis only). The epoch, latched on ``drive/epoch`` before sample 0, is
0 in lock-step (simulation time) and the ROS time of sample 0 in real time (contract).

* ``timing.mode = lockstep``: the drive integrates a period only once the command answering k-1
  has arrived, so the run is deterministic and equals the offline engine. Two samples are in
  flight (state k+1 is published while the controller may still answer k), which hides one round
  trip per period. ``/clock`` carries the sample time every ``timing.clock_divider`` samples.
  Without a command the plant does not move: lock-step needs no safe state.
  Start in any order (docs/ros-native.md): before sample 0 the drive waits, by node name, for the
  nodes of ``timing.lockstep_peers``, and gives up after ``timing.start_timeout`` (exit 1, one line);
  a sample unanswered for :data:`REOFFER_S` is published again, with the same stamp, until answered.
* ``timing.mode = realtime``: absolute deadlines t0 + k dt on the monotonic clock (drift free);
  the loop sleeps in the executor until ``timing.busy_wait`` before the deadline, then spins without
  sleeping, so a command that arrives just before the deadline is still taken. A whole missed
  period is skipped (the plant still integrates it with the held command, so sample time stays
  wall time) and counted; its samples are published late, right away, up to :data:`LATE_PUBLISH_MAX`
  of them (the bag keeps every sample), and a longer stall's are not (``unpublished_periods``). A
  command answering an older sample than k-1 is a deadline miss (held); one older than
  ``timing.command_timeout`` gives 0 V and the status "SAFE STATE" until fresh commands return. Below
  ``timing.min_in_time`` in time over the last second: 0 V, "DEGRADED" (core.lateness).
* A second source on ``drive/command`` (matched publishers, read every tick; a second or an older
  answer for a sample, core.sources.SourceGuard) is an ERROR and, by ``timing.multiple_publishers``,
  0 V or the first command per sample (docs/faults.md); a second ``drive/state`` publisher an ERROR.
* Another system's live drive of the same name and namespace on the domain (nodes.twins): refused,
  exit 2; the drive starts no loop before it has listened for it.
* Inputs: non-finite values, wrong arrays or joint name, stamps not on a sample, answering a sample
  not yet published (future) or not newer than the last accepted (past) are dropped and counted.
  The core clamps the voltage to ``drive.voltage_limit`` and never applies a non-finite one.
* A period whose integration gives a non-finite state keeps the last finite one, applies 0 V, reports
  ERROR (one contract.PLANT_FAULT line) and ends with contract.EXIT_PLANT_FAULT (the run stops at once).
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Generator

from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import EPOCH_TOPIC, EXIT_PLANT_FAULT, IN_TIME_LINE, PLANT_FAULT
from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.lateness import LateGuard
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.timing import (
    NS_PER_S,
    CommandLatch,
    InTimeWindow,
    Schedule,
    Verdict,
    is_sample_stamp,
    remedies,
    sample_of,
    stamp_ns,
    tick_key,
)
from dc_servo_friction.nodes.base import ServoNode
from dc_servo_friction.nodes.command_sources import CommandSources
from dc_servo_friction.nodes.host import ONCE, POLL, Steps, Wait
from dc_servo_friction.nodes.livesets import CheckSpec
from dc_servo_friction.nodes.messages import check_joint_state, epoch_qos, input_qos, joint_state, stamp_of
from dc_servo_friction.nodes.peers import wait_for_peers
from dc_servo_friction.nodes.process import StopFlag, run_node

_RING = 4096  # publish times kept for the command latency (4 s at 1 kHz)
#: Lock-step: an unanswered sample is offered again after this long [s]. Long against a normal answer
#: (sub-millisecond), so a loaded run rarely repeats one; short against a person starting nodes by hand.
REOFFER_S = 0.5
#: Real time: a stall of at most this many whole periods publishes their samples late, one after the other,
#: so every sample is in the bag; a longer one integrates them unpublished (``unpublished_periods``).
LATE_PUBLISH_MAX = 16
#: Real time: the epoch (ROS time of sample 0) is a whole multiple of this [ns], so stamps read plainly.
EPOCH_QUANTUM_NS = 1_000_000


def check_plant(config: Config, dt_s: float) -> None:
    """The plant of ``config`` must be finite, as at start-up (core.drive.DcDrive refuses it)."""
    DcDrive(config.drive, config.friction, dt_s)


class DriveNode(ServoNode):
    """DcDrive behind drive/state, drive/friction, drive/command (and /clock in lock-step)."""

    #: In real time it publishes the diagnostics and log lines of the nodes hosted beside it (nodes.base).
    HOSTS_HOUSEKEEPING = True

    def __init__(self) -> None:
        """Create the plant at rest and the topics."""
        super().__init__("drive")
        cfg = self.config
        self.dt_s = cfg.control.dt_s
        self.lockstep = self.timing.lockstep
        self.plant = DcDrive(cfg.drive, cfg.friction, self.dt_s)
        self.latch = CommandLatch(self.dt_s, self.timing.command_timeout)
        self.sources = CommandSources(self.get_logger())
        self.pub_state = self.data_publisher(JointState, "drive/state")
        self.pub_friction = self.data_publisher(JointState, "drive/friction")
        self.pub_clock = self.create_publisher(Clock, "/clock", 10) if self.lockstep else None
        self.pub_epoch = self.create_publisher(Time, EPOCH_TOPIC, epoch_qos())
        self.sub_cmd = self.subscribe_joint_states("drive/command", self._on_command, input_qos())
        self._state_msg = joint_state()
        self._friction_msg = joint_state()
        self._clock_msg = Clock()
        # Lock-step: the samples published but maybe not yet answered (two are in flight), to re-offer.
        self._in_flight: deque[tuple[int, float, float, float, float]] = deque(maxlen=2)
        self.k = 0  # next sample to publish
        self.published = -1  # last published sample
        self._pub_ns = [0] * _RING
        self.safe = False
        self.publishers_on_state = 1
        self.last_verdict = Verdict.START
        self.applied_voltage = 0.0
        self.plant_fault: str | None = None  # why the plant state went non-finite (then the loop ends)
        self._tick: tuple[int, int, int] | None = None  # realtime: (t0, time of the last tick, its sample) [ns]
        for v in Verdict:
            self.counters[tick_key(v)] = 0
        self.counters["deadline_misses"] = 0
        self.counters["skipped_periods"] = 0
        self.counters["unpublished_periods"] = 0
        self._window = round(1.0 / self.dt_s)  # the in-time window: the last second
        self._advice = remedies(self.timing.rt_priority)
        self.in_time = InTimeWindow(self._window, self._advice)
        self.late = LateGuard(self.timing.min_in_time)
        self.counters["degraded_ticks"] = 0
        self.counters["stale_commands"] = 0

    # ---- configuration ----------------------------------------------------------------------
    def check_spec(self) -> CheckSpec:
        """A runtime change must give a finite plant, as at start-up (core.drive.DcDrive refuses it)."""
        return check_plant, (self.dt_s,)

    def defers_sets(self) -> bool:
        """A set waits for the chores of a sample (nodes.livesets) while the real-time loop runs."""
        return self._tick is not None

    def apply_config(self, config: Config) -> None:
        """New plant parameters keep the plant's state (theta, omega, i_A, z)."""
        old = self.plant
        self.plant = DcDrive(config.drive, config.friction, self.dt_s)
        self.plant.reset(old.theta, old.omega, old.current, old.z)
        self.plant.applied_voltage = old.applied_voltage  # still the voltage of the period that ended
        self.latch.timeout_s = self.timing.command_timeout
        self.late.min_in_time = self.timing.min_in_time

    # ---- inputs -----------------------------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        now = time.monotonic_ns()
        reason = check_joint_state(msg, ("effort",))
        if reason is not None:
            self.reject("drive/command", reason)
            return
        stamp = self.sample_stamp(msg)
        if stamp is None or not is_sample_stamp(stamp, self.dt_s):
            self.reject("drive/command", f"stamp: {stamp_of(msg)} ns is not a sample instant epoch + k*dt")
            return
        j = sample_of(stamp, self.dt_s)
        if j > self.published:
            self.reject("drive/command", f"future: answers sample {j}, newest published is {self.published}")
            return
        if not self.latch.offer(j, float(msg.effort[0])):
            if j == self.latch.newest_k and float(msg.effort[0]) == self.latch.newest_voltage:
                # The same answer again: the controller answers a re-offered lock-step sample once more.
                self.count("duplicate_commands")
                return
            what = "duplicate" if j == self.latch.newest_k else "past"
            self.sources.guard.second_answer(self.published)
            self.count("second_answers")
            self.reject("drive/command", f"{what}: answers sample {j}, already have {self.latch.newest_k}")
            return
        if self.published - j < _RING:
            self.stat("command_latency").add((now - self._pub_ns[j % _RING]) / NS_PER_S)

    # ---- outputs ----------------------------------------------------------------------------
    def _publish_state(self, k: int) -> None:
        p = self.plant
        m = self._state_msg
        self.put_stamp(m, stamp_ns(k, self.dt_s))
        m.position, m.velocity, m.effort = [p.theta], [p.omega], [p.current, p.applied_voltage]
        self._pub_ns[k % _RING] = time.monotonic_ns()
        self.published = k
        self.pub_state.publish(m)
        if self.lockstep:
            self._in_flight.append((k, p.theta, p.omega, p.current, p.applied_voltage))

    def _reoffer(self) -> None:
        """Lock-step: publish the unanswered samples again (a peer whose reader matched late gets them now)."""
        answered = -1 if self.latch.newest_k is None else self.latch.newest_k
        m = joint_state()
        for k, theta, omega, current, applied in self._in_flight:
            if k > answered:
                self.put_stamp(m, stamp_ns(k, self.dt_s))
                m.position, m.velocity, m.effort = [theta], [omega], [current, applied]
                self.pub_state.publish(m)
                self.count("reoffered_samples")

    def _publish_friction(self, k: int) -> None:
        m = self._friction_msg
        self.put_stamp(m, stamp_ns(k, self.dt_s))
        m.effort = [self.plant.friction_torque]
        self.pub_friction.publish(m)

    def _advance(self, k: int) -> None:
        """Latch the command for [t_k, t_k+1] and integrate the plant over it."""
        two = self.sources.tick(k, self.sub_cmd.get_publisher_count(), self.timing.multiple_publishers)
        blocked = two and self.timing.multiple_publishers == "safe_state"
        u, verdict = self.latch.latch(k, blocked)
        self.counters[tick_key(verdict)] += 1
        if verdict is not Verdict.START:
            self.in_time.add(verdict is Verdict.IN_TIME)
            if not self.lockstep and self.late.update(self.in_time) is not None:
                line = self.late.line(k, self.in_time, self._advice)
                if self.late.active:  # one call site per severity (rclpy's logger requires it)
                    self.get_logger().error(line)
                else:
                    self.get_logger().info(line)
        if self.late.active:  # too few commands in time: 0 V (core.lateness)
            u = 0.0
            self.counters["degraded_ticks"] += 1
        if verdict in (Verdict.LATE, Verdict.SAFE):
            self.counters["deadline_misses"] += 1
        if verdict is Verdict.SAFE:
            self.counters["stale_commands"] += 1
        safe = verdict in (Verdict.SAFE, Verdict.BLOCKED)
        if safe != self.safe:
            self.safe = safe
            if safe:
                self.get_logger().warning(f"SAFE STATE at sample {k}: 0 V ({self._why_safe(verdict)})")
            else:
                self.get_logger().info(f"fresh commands at sample {k}: leaving the safe state")
        self.last_verdict = verdict
        p = self.plant
        if self.plant_fault is not None:
            return  # frozen at the last finite state until the loop ends
        before = (p.theta, p.omega, p.current, p.z)
        p.step(u)
        if not (math.isfinite(p.theta) and math.isfinite(p.omega) and math.isfinite(p.current)):
            self._enter_plant_fault(k, u, before)
        self.applied_voltage = p.applied_voltage
        self.samples += 1

    def _enter_plant_fault(self, k: int, u: float, before: tuple[float, float, float, float]) -> None:
        """Keep the last finite state, 0 V, and report: the loop then ends with EXIT_PLANT_FAULT."""
        p = self.plant
        got = f"theta = {p.theta!r} rad, omega = {p.omega!r} rad/s, i_A = {p.current!r} A"
        self.plant_fault = f"the plant state went non-finite over sample {k} at {u:g} V ({got})"
        p.reset(*before)  # applied_voltage 0: the safe state
        self.safe = True
        self.get_logger().error(f"{PLANT_FAULT}: {self.plant_fault}: safe state (0 V), the drive stops")
        self._diag_last_ns = 0  # publish the ERROR now
        self.maybe_publish_diagnostics()

    def _why_safe(self, verdict: Verdict) -> str:
        if verdict is Verdict.BLOCKED:
            return "a second source on drive/command"
        return f"newest command older than timing.command_timeout = {self.timing.command_timeout} s"

    # ---- housekeeping -----------------------------------------------------------------------
    def _housekeeping(self, now: int) -> None:
        """The drive's diagnostics when due, else one piece of the hosted chores (:meth:`hosted_chores`)."""
        if self.diagnostics_due(now):
            m = self.count_publishers("drive/state")
            if m > 1 and m != self.publishers_on_state:
                self.get_logger().error(f"{m} publishers on drive/state: another drive (or a replay) on this domain")
            self.publishers_on_state = m
            self.maybe_publish_diagnostics(now)
            return
        self.hosted_chores(now)

    def status(self) -> tuple[int, str]:
        """ERROR for a plant fault or two sources, WARN in the safe state, else the last second's in-time level."""
        if self.plant_fault is not None:
            return 2, f"{PLANT_FAULT}: {self.plant_fault}"
        if self.sources.two:
            return 2, "a second source on drive/command (two answers for one sample)"
        if self.sources.publishers > 1:
            return 2, f"{self.sources.publishers} publishers on drive/command"
        if self.publishers_on_state > 1:
            return 2, f"{self.publishers_on_state} publishers on drive/state"
        if self.late.active:
            return 2, f"DEGRADED: 0 V, {100 * self.in_time.fraction:.1f} % of the last second's commands in time"
        if self.safe:
            return 1, "SAFE STATE: 0 V, no fresh command"
        if not self.lockstep and self.in_time.filled:
            print(f"{IN_TIME_LINE}{self.in_time.fraction:.4f}", flush=True)  # for dc-servo run's progress
        level, line = self.in_time.level(), self.in_time.describe()
        said = self.in_time.changed()  # said once per change (one call site per severity)
        if said == 2:
            self.get_logger().error(line)
        elif said == 1:
            self.get_logger().warning(line)
        elif said == 0:
            self.get_logger().info(line)
        return (level, line) if level else (0, "running")

    def extra_values(self) -> dict[str, str]:
        """Drive state for diagnostics."""
        return {
            "mode": self.timing.mode,
            "sample": str(self.published),
            "safe_state": str(self.safe).lower(),
            "degraded": str(self.late.active).lower(),
            "applied_voltage_v": f"{self.applied_voltage:.6g}",
            "last_verdict": self.last_verdict.value,
            "command_publishers": str(self.sources.publishers),
            "state_publishers": str(self.publishers_on_state),
            "second_source": str(self.sources.two).lower(),
            **self._drift(),
        }

    def _drift(self) -> dict[str, str]:
        """Wall time minus sample time elapsed at the last real-time tick [ms] (drift-free: < 1 period)."""
        if self._tick is None:
            return {}
        t0, at, k = self._tick
        return {"drift_ms": f"{(at - t0 - stamp_ns(k, self.dt_s)) / 1e6:.4f}"}

    # ---- loops ------------------------------------------------------------------------------
    def steps(self, stop: StopFlag) -> Steps:
        """Wait for the peers, then run the selected timing mode until stopped (1: peers never came)."""
        self._advice = remedies(self.timing.rt_priority, composed=len(self.process_nodes) > 1)
        self.in_time = InTimeWindow(self._window, self._advice)
        if not (yield from wait_for_peers(self, stop)):
            return 0 if stop else 1
        self.started_ns = time.monotonic_ns()
        if self.lockstep:
            yield from self._run_lockstep(stop)
        else:
            yield from self._run_realtime(stop)
        return EXIT_PLANT_FAULT if self.plant_fault is not None else 0

    def _publish_epoch(self, epoch_ns: int) -> None:
        """Stamp from now on with ``epoch_ns`` (ROS time of sample 0 [ns]) and latch it on drive/epoch."""
        self.epoch_ns = epoch_ns
        sec, nanosec = divmod(epoch_ns, NS_PER_S)
        self.pub_epoch.publish(Time(sec=sec, nanosec=nanosec))

    def _realtime_epoch(self) -> int:
        """Real time: publish the epoch, a whole ms of ROS time about 10 ms ahead; return it on the monotonic clock."""
        ros_now, mono_now = self.get_clock().now().nanoseconds, time.monotonic_ns()
        epoch = -(-(ros_now + NS_PER_S // 100) // EPOCH_QUANTUM_NS) * EPOCH_QUANTUM_NS
        self._publish_epoch(epoch)
        return mono_now + epoch - ros_now

    def _run_lockstep(self, stop: StopFlag) -> Generator[Wait, None, None]:
        divider = self.timing.clock_divider
        self._publish_epoch(0)  # the simulation time: stamps are what /clock says
        self._publish_state(0)
        k = 0
        while not stop:
            if k > 0 and (self.latch.newest_k is None or self.latch.newest_k < k - 1):
                waited = time.monotonic_ns()
                last = waited
                offered = waited
                while not stop and (self.latch.newest_k is None or self.latch.newest_k < k - 1):
                    yield ONCE, 0.05
                    now = time.monotonic_ns()
                    if now - offered > REOFFER_S * NS_PER_S:
                        offered = now
                        self._reoffer()
                    if now - waited > 0.5 * NS_PER_S:
                        last = self.wait_log([f"drive/command answering sample {k - 1}"], last)
                        self._housekeeping(now)
                if stop:
                    break
            self._advance(k)
            if self.plant_fault is not None:
                break
            self._publish_state(k + 1)
            self._publish_friction(k)
            k += 1
            if self.pub_clock is not None and k % divider == 0:
                t = stamp_ns(k, self.dt_s)
                self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(t, NS_PER_S)
                self.pub_clock.publish(self._clock_msg)
            if (k & 63) == 0:
                self._housekeeping(time.monotonic_ns())
        self.k = k

    def _run_realtime(self, stop: StopFlag) -> Generator[Wait, None, None]:
        dt_s = self.dt_s
        busy_ns = int(self.timing.busy_wait * NS_PER_S)
        # Non-critical work of sample k (friction, diagnostics) waits until the command answering k
        # is in, or until this long before the next deadline: it never delays the round trip.
        late_work_ns = busy_ns + int(0.3 * dt_s * NS_PER_S)
        catch_up_ns = int(0.25 * dt_s * NS_PER_S)
        sched = Schedule(self._realtime_epoch(), dt_s)
        jitter = self.stat("jitter")
        for node in self.housemates:
            node.deferred = True
        k = 0
        chores = -1  # sample whose friction is still to publish
        while not stop:
            deadline = sched.deadline(k)
            while True:
                now = time.monotonic_ns()
                rem = deadline - now
                if chores >= 0 and (rem < late_work_ns or self.latch.answered(chores)):
                    self._publish_friction(chores)
                    chores = -1
                    self._housekeeping(now)
                    continue
                if rem <= 0:
                    break
                yield (ONCE, (rem - busy_ns) / NS_PER_S) if rem > busy_ns else POLL
            skip = sched.overdue(k, now)
            late = skip <= LATE_PUBLISH_MAX  # a short stall: its samples are published late, the bag stays whole
            for _ in range(skip):  # whole periods missed: integrate them with the held command, stay aligned
                if late:
                    self._publish_state(k)
                self._advance(k)
                if late:
                    self._publish_friction(k)
                    # Its answer (or a quarter period) before the next: the controller's keep-last reader
                    # takes each one, and the catch-up converges (each late sample costs < dt / 4).
                    until = time.monotonic_ns() + catch_up_ns
                    while not self.latch.answered(k) and time.monotonic_ns() < until:
                        yield POLL
                k += 1
            if skip:
                self.counters["skipped_periods"] += skip
                if not late:
                    self.counters["unpublished_periods"] += skip
                now = time.monotonic_ns()
            jitter.add((now - sched.deadline(k)) / NS_PER_S)
            self._tick = (sched.t0_ns, now, k)
            # Publish sample k first (latency); the latch then takes the newest command received by
            # the deadline (no callback runs in between) for [t_k, t_k+1].
            self._publish_state(k)
            self._advance(k)
            if self.plant_fault is not None:
                break
            chores = k
            k += 1
        self.k = k


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction drive`."""
    return run_node("drive", DriveNode, argv)


if __name__ == "__main__":
    sys.exit(main())

"""The base of every node: its schema parameters, Config and TimingParams, input checks, diagnostics, report.

Nodes are thin adapters: a callback converts a message to floats, calls the core
(:mod:`dc_servo_friction.core`), and converts back. No equation lives here. The process around a
node (signals, executor, watchdog) is :mod:`dc_servo_friction.nodes.process`.
"""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import (
    DRIVE_STATE_LONGEST,
    EPOCH_TOPIC,
    JOINT_STATE_FIELDS,
    PROCESS_NODES_KEY,
    sample_time_ns,
    timing_report_line,
    topic_path,
)
from dc_servo_friction.core.schema import owned_keys
from dc_servo_friction.core.timing import NS_PER_S, Gate, StampGate, Stats
from dc_servo_friction.nodes.cdr import decode_joint_state
from dc_servo_friction.nodes.host import ONCE, Steps
from dc_servo_friction.nodes.livesets import LiveSets
from dc_servo_friction.nodes.messages import (
    MAX_JOINT_STATE_BYTES,
    check_joint_state,
    data_qos,
    epoch_qos,
    set_stamp,
    stamp_of,
    time_ns,
)
from dc_servo_friction.nodes.owner import OwnerFollow
from dc_servo_friction.nodes.peers import subscribed_nodes
from dc_servo_friction.nodes.settable import SettableNode
from dc_servo_friction.nodes.twins import INSTANCE_KEY, LISTEN_S, TwinWatch

#: The node that records every data topic (waited for by name in lock-step).
RECORDER_NAME = "recorder"

if TYPE_CHECKING:
    from dc_servo_friction.nodes.process import StopFlag


class ServoNode(SettableNode):
    """Base of the five nodes: their schema parameters (nodes.settable), input checks and diagnostics.

    Attributes:
        epoch_ns: ROS time of the drive's sample 0 [ns]: a header stamp is epoch + t_k (contract).
            0 in lock-step; in real time the drive's, from ``drive/epoch`` (None until it arrived).
    """

    #: Executor of the process: "events" (EventsExecutor) or "waitset" (see nodes.process; :meth:`executor_kind`).
    EXECUTOR = "events"
    #: Whether ``timing.stop_timeout`` counts from the stop request (else from the loop's end).
    WATCHDOG_FROM_STOP = True
    #: Whether it does the :attr:`deferred` housekeeping of the nodes hosted beside it (the drive).
    HOSTS_HOUSEKEEPING = False

    def __init__(self, name: str) -> None:
        """Declare the node's schema parameters (nodes.settable) and the diagnostics publisher.

        Raises:
            ConfigError: an override (params file or ``-p``) is invalid; the message names it.
        """
        super().__init__(name)
        self.epoch_ns: int | None = 0 if self.timing.lockstep else None
        owned = owned_keys(name)
        #: Where another node owns some of this node's keys: takes its values (nodes.owner).
        self.owner_follow = OwnerFollow(self, *owned) if owned is not None else None
        self.rejected: dict[str, int] = {}
        self.counters: dict[str, int] = {}
        self.stats: dict[str, Stats] = {}
        self.samples = 0  # samples handled (achieved rate)
        #: The nodes of this node's process (set by nodes.process.run_nodes): more than one when composed.
        self.process_nodes: tuple[str, ...] = (name,)
        #: True while a real-time drive in this process publishes this node's diagnostics and notes for it,
        #: where a period has slack (nodes.drive): the node's own loop then leaves them.
        self.deferred = False
        #: The other nodes of its process, when it does their housekeeping (:data:`HOSTS_HOUSEKEEPING`).
        self.housemates: list[ServoNode] = []
        self._data_publishers: list[tuple[str, Any]] = []
        self._diag_pub = self.create_publisher(DiagnosticArray, topic_path("diagnostics"), 10)
        self._diag_last_ns = time.monotonic_ns()
        self._diag_last_samples = 0
        self._diag_last_cpu_ns = time.process_time_ns()
        self._cpu_started_ns = self._diag_last_cpu_ns
        self._log_last_ns = 0
        self.started_ns = time.monotonic_ns()
        #: Set by the process (nodes.process.run_node): a refusal stops the loop through it.
        self.stop_flag: StopFlag | None = None
        self.twins = TwinWatch(self, self._refuse)
        #: Sets while the real-time loop runs: checked off the loop, taken at a sample boundary (nodes.livesets).
        self.live_sets = LiveSets(self)

    def executor_kind(self) -> str:
        """The executor of this node alone in its process: :data:`EXECUTOR` (the followers: by timing mode)."""
        return self.EXECUTOR

    def _refuse(self, line: str) -> None:
        """Another system of ours runs here (nodes.twins): log the line and stop (the process exits 2)."""
        self.get_logger().error(line)
        if self.stop_flag is not None:
            self.stop_flag.set(signal.SIGTERM)

    # ---- topics -----------------------------------------------------------------------------
    def data_publisher(self, msg_type: Any, topic: str) -> Any:
        """A publisher of a data topic (data QoS), counted by :meth:`unmatched_publishers`."""
        pub = self.create_publisher(msg_type, topic, data_qos())
        self._data_publishers.append((topic, pub))
        return pub

    def unmatched_publishers(self) -> list[str]:
        """Data topics with fewer matched subscriptions than ``timing.wait_subscribers``.

        In lock-step with the recorder among ``timing.lockstep_peers``, also every data topic the
        recorder does not subscribe to yet, by name in this node's own graph (which is updated when
        this node's writer matches the recorder's reader): a count cannot tell the recorder from the
        drive on ``drive/command``, and the drive cannot see whether the recorder matched another
        node's writer, so without this the first samples of a late-matched topic were not recorded.
        """
        want = self.timing.wait_subscribers
        recorded = self.timing.lockstep and RECORDER_NAME in self.timing.peers and self.get_name() != RECORDER_NAME
        out = []
        for topic, pub in self._data_publishers:
            n = pub.get_subscription_count()
            if n < want:
                out.append(f"{topic} subscribers {n}/{want}")
            if recorded and RECORDER_NAME not in subscribed_nodes(self, topic):
                out.append(f"{RECORDER_NAME} (a {topic} subscriber)")
        return out

    def start_conditions(self) -> list[str]:
        """What the node still waits for before it starts its work (empty: ready).

        :meth:`unmatched_publishers`, and the first :data:`~dc_servo_friction.nodes.twins.LISTEN_S` of
        listening for another system (nodes.twins).
        """
        what = self.unmatched_publishers()
        self.twins.poll()
        if self.twins.twin is not None:
            what.append(f"the refusal (a live namesake, process {self.twins.twin})")
        elif self.twins.listened_s() < LISTEN_S:
            what.append(f"{LISTEN_S:g} s of listening on /diagnostics for another system")
        return what

    def wait_log(self, what: list[str], last_ns: int) -> int:
        """Log what the node waits for every ``timing.peer_log_period``; return the new last-log time [ns].

        Waiting loops call it on every spin, so it also writes the lines of :meth:`note_later`.
        """
        if self.notes:
            self.flush_notes()
        now = time.monotonic_ns()
        if what and now - last_ns >= self.timing.peer_log_period * NS_PER_S:
            self.get_logger().info("waiting for " + "; ".join(what))
            return now
        return last_ns

    # ---- stamps -----------------------------------------------------------------------------
    def follow_epoch(self) -> None:
        """Real time: take the epoch of the stamps from ``drive/epoch`` (a new epoch: the drive restarted)."""
        if not self.timing.lockstep:
            self._epoch_sub = self.create_subscription(Time, EPOCH_TOPIC, self._on_epoch, epoch_qos())

    def _on_epoch(self, msg: Time) -> None:
        epoch = time_ns(msg)
        if epoch != self.epoch_ns:
            self.epoch_ns = epoch
            self.get_logger().info(f"drive epoch {epoch} ns: sample k is stamped epoch + k dt")
            self.on_epoch()

    def on_epoch(self) -> None:
        """Called when the epoch arrived or changed (subclasses)."""

    def sample_stamp(self, msg: Any) -> int | None:
        """Sample time t_k [ns] of ``msg``'s header stamp; None while the epoch is unknown."""
        return None if self.epoch_ns is None else sample_time_ns(stamp_of(msg), self.epoch_ns)

    def put_stamp(self, msg: Any, t_ns: int) -> None:
        """Stamp ``msg`` for sample time ``t_ns`` [ns]: epoch + t_k."""
        set_stamp(msg, (self.epoch_ns or 0) + t_ns)

    # ---- inputs -----------------------------------------------------------------------------
    def accept_drive_state(self, msg: JointState, gate: StampGate) -> tuple[int, Gate] | None:
        """Validate one drive/state message (fields, then stamp); drop and count it if it is bad.

        A sample offered again (same stamp as the newest accepted: the lock-step drive re-offers an
        unanswered sample) is no error: it is counted as ``duplicates`` and handed to
        :meth:`on_duplicate`.

        Returns:
            (sample time t_k [ns], verdict OK or RESTART) for a usable sample, else None (already
            rejected).
        """
        reason = check_joint_state(msg, JOINT_STATE_FIELDS, DRIVE_STATE_LONGEST)
        if reason is not None:
            self.reject("drive/state", reason)
            return None
        stamp = self.sample_stamp(msg)
        if stamp is None:
            self.reject("drive/state", f"epoch: no {EPOCH_TOPIC} received yet, so the stamp names no sample")
            return None
        verdict = gate.check(stamp)
        if verdict is Gate.DUPLICATE:
            self.count("duplicates")
            self.on_duplicate(stamp)
            return None
        if verdict is Gate.PAST or verdict is Gate.FUTURE:
            self.reject("drive/state", f"{verdict.value}: sample time {stamp} ns, newest accepted {gate.last_ns} ns")
            return None
        return stamp, verdict

    def on_duplicate(self, stamp: int) -> None:
        """The drive/state sample of sample time ``stamp`` [ns] arrived again (subclasses may answer it again)."""

    def subscribe_joint_states(
        self, topic: str, callback: Callable[[JointState], None], qos: QoSProfile
    ) -> Subscription:
        """Subscribe to JointStates on ``topic``, rejecting an oversized one by its serialized length.

        The subscription takes the serialized bytes; one longer than :data:`MAX_JOINT_STATE_BYTES` is
        rejected as ``length`` without being deserialized (an 8 MB array would cost 8 MB of Python
        objects and the time to build them), the others are decoded (nodes.cdr) and handed to ``callback``.
        """

        def on_raw(data: bytes) -> None:
            if len(data) > MAX_JOINT_STATE_BYTES:
                self.reject(topic, f"length: {len(data)} bytes serialized (at most {MAX_JOINT_STATE_BYTES})")
                return
            callback(decode_joint_state(data))  # nodes.cdr: struct, not rclpy's conversion (a fifth of the time)

        return self.create_subscription(JointState, topic, on_raw, qos, raw=True)

    def reject(self, topic: str, reason: str) -> None:
        """Drop one input message: count it (diagnostics) and log at a limited rate.

        ``reason`` is ``"<code>: <detail>"``; the counter ``"<topic>: <code>"`` goes to diagnostics.
        """
        key = f"{topic}: {reason.partition(':')[0]}"
        self.rejected[topic] = self.rejected.get(topic, 0) + 1
        self.counters[key] = self.counters.get(key, 0) + 1
        now = time.monotonic_ns()
        if now - self._log_last_ns > NS_PER_S:
            self._log_last_ns = now
            self.get_logger().warning(
                f"dropped a message on {topic}: {reason} ({self.rejected[topic]} dropped on this topic so far)"
            )

    def count(self, key: str, n: int = 1) -> None:
        """Increment a named counter reported in diagnostics."""
        self.counters[key] = self.counters.get(key, 0) + n

    def stat(self, key: str) -> Stats:
        """The named timing statistics (created on first use)."""
        s = self.stats.get(key)
        if s is None:
            s = self.stats[key] = Stats()
        return s

    # ---- diagnostics ------------------------------------------------------------------------
    def status(self) -> tuple[int, str]:
        """(level, message) of the node's diagnostics status."""
        return 0, "ok"

    def extra_values(self) -> dict[str, str]:
        """Node-specific key/values of the diagnostics status."""
        return {}

    def hosted_chores(self, now_ns: int) -> None:
        """One piece of the deferred work of this node and those it hosts (:data:`HOSTS_HOUSEKEEPING`), per call.

        The diagnostics or a log line of a hosted node, else a step of a live set (nodes.livesets; the
        hosted followers leave theirs to this), else what the hosted nodes' changes prepared off the loop
        sent back (:meth:`read_ahead`).
        """
        for node in self.housemates:
            if node.notes or node.diagnostics_due(now_ns):
                node.maybe_publish_diagnostics(now_ns, slack=True)
                return
        for node in (*self.housemates, self):
            if node.live_sets.queue:
                node.live_sets.slot()
                return
        for node in self.housemates:
            node.read_ahead()

    def diagnostics_due(self, now_ns: int) -> bool:
        """True once a diagnostics period has passed since the last publish."""
        return now_ns - self._diag_last_ns >= self.timing.diagnostics_period * NS_PER_S

    def maybe_publish_diagnostics(self, now_ns: int | None = None, slack: bool = False) -> None:
        """Publish diagnostics if a diagnostics period has passed (cheap otherwise).

        While :attr:`deferred`, only the drive's call in a period's slack (``slack``) does it. A waiting log
        line (:meth:`note_later`) goes first, one per call (each costs about half a millisecond).
        """
        if self.deferred and not slack:
            return
        if self.notes:
            self.flush_notes(1)
            return
        now = time.monotonic_ns() if now_ns is None else now_ns
        if not self.diagnostics_due(now):
            return
        span = (now - self._diag_last_ns) / NS_PER_S
        n = self.samples - self._diag_last_samples
        rate = n / span if span > 0 else 0.0
        cpu_ns = time.process_time_ns()  # the whole process: this node and its middleware threads
        cpu = (cpu_ns - self._diag_last_cpu_ns) / NS_PER_S
        self._diag_last_ns, self._diag_last_samples, self._diag_last_cpu_ns = now, self.samples, cpu_ns
        level, message = self.status()
        kv: dict[str, str] = {"achieved_rate_hz": f"{rate:.1f}", "samples": str(self.samples)}
        kv["cpu_cores"] = f"{cpu / span:.3f}" if span > 0 else "nan"
        kv["cpu_us_per_sample"] = f"{cpu / n * 1e6:.1f}" if n > 0 else "nan"
        if len(self.process_nodes) > 1:  # the CPU figures are the whole process's, shared by these nodes
            kv[PROCESS_NODES_KEY] = " ".join(self.process_nodes)
        for name, s in self.stats.items():
            w = s.window()
            for q in ("p50", "p99", "max"):
                kv[f"{name}_{q}_us"] = f"{w[q] * 1e6:.1f}"
            s.roll()
        kv["rejected_messages"] = str(sum(self.rejected.values()))
        for key, value in sorted(self.counters.items()):
            kv[key] = str(value)
        kv.update(self.extra_values())
        kv[INSTANCE_KEY] = self.twins.instance
        st = DiagnosticStatus(level=bytes([level]), name=self.get_fully_qualified_name(), message=message)
        st.hardware_id = "dc_servo_friction"
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(arr)

    def timing_report(self) -> dict[str, Any]:
        """Timing statistics over the whole run (printed at shutdown)."""
        wall = (time.monotonic_ns() - self.started_ns) / NS_PER_S
        out: dict[str, Any] = {"node": self.get_name(), "samples": self.samples, "wall_s": round(wall, 3)}
        cpu = (time.process_time_ns() - self._cpu_started_ns) / NS_PER_S
        out["cpu_s"] = round(cpu, 3)
        out["cpu_us_per_sample"] = round(cpu / self.samples * 1e6, 1) if self.samples else None
        if len(self.process_nodes) > 1:
            out[PROCESS_NODES_KEY] = " ".join(self.process_nodes)
        for name, s in self.stats.items():
            out[name + "_s"] = {k: (v if k == "n" else float(f"{v:.3e}")) for k, v in s.run().items()}
        out["rejected"] = dict(self.rejected)
        out["counters"] = dict(self.counters)
        out.update(self.extra_values())
        return out

    def print_report(self) -> None:
        """Print the timing statistics: one readable line per statistic and one strict-JSON line."""
        rep = self.timing_report()
        per = rep["cpu_us_per_sample"]
        cpu = f", CPU {rep['cpu_s']} s" + (f" ({per:g} us per sample)" if per is not None else "")
        lines = [f"[{self.get_name()}] timing: {rep['samples']} samples in {rep['wall_s']} s{cpu}"]
        for name, s in self.stats.items():
            r = s.run()
            if r["n"]:
                lines.append(
                    f"[{self.get_name()}]   {name}: p50 {r['p50'] * 1e6:.0f} us, p99 {r['p99'] * 1e6:.0f} us, "
                    f"max {r['max'] * 1e6:.0f} us (n = {int(r['n'])})"
                )
        if self.counters:
            lines.append(f"[{self.get_name()}]   counters: {json.dumps(self.counters, sort_keys=True)}")
        print("\n".join(lines), flush=True)
        print(timing_report_line(rep), flush=True)

    # ---- the loop ---------------------------------------------------------------------------
    def steps(self, stop: StopFlag) -> Steps:
        """The node's loop: yields its waits until stopped, returns the exit code (nodes.host; subclasses override)."""
        while not stop:
            yield ONCE, 0.1
            self.maybe_publish_diagnostics()
        return 0

"""What every node of the system shares: schema parameters, QoS, input checks, diagnostics, main().

The process entry point runs its own spin loop and handles the signals itself.

Nodes are thin adapters: a callback converts a message to floats, calls the core
(:mod:`dc_servo_friction.core`), and converts back. No equation lives here.

Design decisions (see also the README's topic contract):

* QoS of state and command topics: reliable, keep-last, depth :data:`QOS_DEPTH` = 1000 (one second
  at 1 kHz). In lock-step the closed loop never has more than two samples in flight, so nothing is
  dropped; the depth is for readers that lag (the recorder): a reader may fall a whole second
  behind before a sample is lost.
* The followers (model, reference) need only the newest drive sample: they subscribe to
  ``drive/state`` with :func:`newest_qos` (reliable, keep-last 1). Whatever they did not take
  is replaced by the next sample, so a follower that falls behind skips to the present
  instead of working through a backlog.
* Executor: ``rclpy.experimental.EventsExecutor`` (about half the cost per message of the
  SingleThreadedExecutor) for drive, controller and recorder, spun by our own loop with
  ``spin_once(timeout)`` because in this rclpy it ignores SIGINT; SIGINT/SIGTERM set a flag
  (rclpy's own handler is disabled), the loop ends, the node prints its timing statistics and the
  process exits 0. Shutdown is bounded: from the stop request (the recorder: from the closed bag)
  the node has ``timing.stop_timeout`` to finish; past it a watchdog (``faulthandler``, a C thread
  that needs no GIL) prints the stacks of every thread and exits 1, so a teardown stuck in the
  middleware is reported and cannot outlive its supervisor. Teardown order: executor shutdown,
  node destruction, context shutdown. The one stuck teardown caught so far is Fast DDS's: its
  participant can livelock when it is destroyed while peers' departures arrive, which is why
  supervisors stop nodes one at a time (:mod:`dc_servo_friction.shutdown`).
  The EventsExecutor queues one C++ event per arriving message in an unbounded queue: a
  process that cannot keep up grows without limit (the 1 kHz soak measured +84 % RSS in a
  starved model). The followers therefore use the wait-set SingleThreadedExecutor
  (``ServoNode.EXECUTOR = "waitset"``), whose only backlog is the bounded DDS history.
* Parameters: every :class:`~dc_servo_friction.core.schema.ParamSpec` becomes a declared
  parameter with a ``ParameterDescriptor`` (description with unit and range, range, read_only). The
  values are validated by the core (``validate_value`` and ``Config.from_values``) before they
  are declared; an invalid value ends the process with exit code 2 and the core's one-line message.
  Runtime changes are validated as a whole new Config and applied only if all of it is valid.
"""

from __future__ import annotations

import ctypes
import faulthandler
import gc
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.utilities import try_shutdown
from sensor_msgs.msg import JointState

from dc_servo_friction.contract import JOINT_NAME, TIMING_JSON
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import Trajectory, sample
from dc_servo_friction.core.schema import SCHEMA, SPECS, ConfigError, ParamSpec, Value, suggest, validate_value
from dc_servo_friction.core.timing import NS_PER_S, Gate, StampGate, Stats
from dc_servo_friction.rosenv import SUPERVISOR_ENV

#: Depth of the reliable keep-last history of every data topic (see the module docstring).
QOS_DEPTH = 1000
#: Exit code of a node refused because of a bad parameter (as the CLI).
EXIT_CONFIG = 2
#: Groups of the schema; an override in one of them that is not a key is a typo and refused.
SCHEMA_GROUPS = frozenset(spec.key.partition(".")[0] for spec in SCHEMA)
#: ROS's own parameters a node may receive.
ROS_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
_BIG = sys.float_info.max
_FIELDS = ("position", "velocity", "effort")


def data_qos() -> QoSProfile:
    """QoS of state and command topics: reliable, volatile, keep-last :data:`QOS_DEPTH`."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=QOS_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def newest_qos() -> QoSProfile:
    """QoS of a follower's ``drive/state`` subscription: reliable, volatile, keep-last 1 (the newest sample)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ParameterDescriptor of one schema entry (type, description with unit and range, read_only)."""
    kinds = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER}
    kinds.update({float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING})
    kinds[list] = ParameterType.PARAMETER_DOUBLE_ARRAY
    unit = f" [{spec.unit}]" if spec.unit else ""
    desc = ParameterDescriptor(
        name=spec.key,
        type=kinds[spec.kind],
        description=f"{spec.description}{unit}",
        additional_constraints=f"allowed: {spec.range_text()}",
        read_only=spec.read_only,
    )
    bounded = spec.low is not None or spec.high is not None
    if spec.kind is float and bounded:
        lo = -_BIG if spec.low is None else float(spec.low)
        hi = _BIG if spec.high is None else float(spec.high)
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    elif spec.kind is int and bounded:
        lo_i = -(2**63) if spec.low is None else int(spec.low)
        hi_i = 2**63 - 1 if spec.high is None else int(spec.high)
        desc.integer_range = [IntegerRange(from_value=lo_i, to_value=hi_i, step=1)]
    return desc


def plain(value: Any) -> Any:
    """A parameter value as a plain Python value (arrays become lists)."""
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return list(value)


def stamp_of(msg: Any) -> int:
    """Header stamp [ns] of a stamped message."""
    s = msg.header.stamp
    return int(s.sec) * NS_PER_S + int(s.nanosec)


def set_stamp(msg: Any, stamp: int) -> None:
    """Set the header stamp of ``msg`` to ``stamp`` [ns]."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS_PER_S)


def joint_state() -> JointState:
    """A JointState naming the contract's joint (reused for every publish of one topic)."""
    msg = JointState()
    msg.name = [JOINT_NAME]
    return msg


#: Fields every drive/state message must carry (theta, omega, i_A).
DRIVE_STATE_FIELDS = ("position", "velocity", "effort")


def check_joint_state(msg: JointState, required: Iterable[str]) -> str | None:
    """Return why ``msg`` is invalid, or None.

    Valid: name == [JOINT_NAME]; each required field has exactly one entry; the other fields are
    empty or have one entry; every entry is finite.
    """
    names = msg.name
    if len(names) != 1 or names[0] != JOINT_NAME:
        return f"name: wrong joint name {list(names)!r} (expected [{JOINT_NAME!r}])"
    for name in _FIELDS:
        values = getattr(msg, name)
        n = len(values)
        if name in required:
            if n != 1:
                return f"length: {name} has {n} entries (expected 1)"
        elif n > 1:
            return f"length: {name} has {n} entries (expected 0 or 1)"
        for v in values:
            if not math.isfinite(v):
                return f"non-finite: {name} = {v!r}"
    return None


def reference_at(traj: Trajectory, k: int) -> tuple[float, float]:
    """(theta_ref, omega_ref) of sample k; after the last sample the last position is held at rest."""
    n = len(traj)
    if k < n:
        return float(traj.position[k]), float(traj.velocity[k])
    return float(traj.position[n - 1]), 0.0


#: prctl(2) option: the signal this process gets when its parent dies.
PR_SET_PDEATHSIG = 1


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


class ServoNode(Node):
    """Base of the four nodes: schema parameters, Config, input checks and diagnostics."""

    #: Executor of the process: "events" (EventsExecutor) or "waitset" (see the module docstring).
    EXECUTOR = "events"
    #: Whether ``timing.stop_timeout`` counts from the stop request (else from the loop's end).
    WATCHDOG_FROM_STOP = True

    def __init__(self, name: str) -> None:
        """Declare every schema parameter (validated by the core) and the diagnostics publisher.

        Raises:
            ConfigError: an override (params file or ``-p``) is invalid; the message names it.
        """
        super().__init__(name)
        self.values = self._validated_overrides()
        self.config = Config.from_values(self.values)
        for spec in SCHEMA:
            self.declare_parameter(spec.key, self.values[spec.key], descriptor(spec), ignore_override=True)
        self._pending: dict[str, Value] | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.rejected: dict[str, int] = {}
        self.counters: dict[str, int] = {}
        self.stats: dict[str, Stats] = {}
        self.samples = 0  # samples handled (achieved rate)
        self._data_publishers: list[tuple[str, Any]] = []
        self._diag_pub = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        self._diag_last_ns = time.monotonic_ns()
        self._diag_last_samples = 0
        self._log_last_ns = 0
        self.started_ns = time.monotonic_ns()

    # ---- parameters -------------------------------------------------------------------------
    def timing(self, key: str) -> Any:
        """Value of ``timing.<key>`` (read once into ``self.values``; never get_parameter in a callback)."""
        return self.values[f"timing.{key}"]

    def _validated_overrides(self) -> dict[str, Value]:
        overrides: Mapping[str, Parameter] = getattr(self, "_parameter_overrides", {})
        values: dict[str, Value] = {spec.key: plain(spec.default) for spec in SCHEMA}
        for key, param in overrides.items():
            if key in SPECS:
                values[key] = validate_value(key, plain(param.value))
            elif key.partition(".")[0] in SCHEMA_GROUPS and key not in ROS_PARAMETERS:
                msg = f"unknown parameter {key!r}{suggest(key)}"
                raise ConfigError(msg)
        Config.from_values(values)  # cross-field rules (Fs >= Fc, table shape) before anything starts
        return values

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        new = dict(self.values)
        try:
            for p in params:
                if p.name not in SPECS:
                    continue
                if SPECS[p.name].read_only:
                    return SetParametersResult(successful=False, reason=f"{p.name} is read-only")
                new[p.name] = validate_value(p.name, plain(p.value))
            Config.from_values(new)
            self.check_values(new)
        except ConfigError as exc:
            self._pending = None
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = new
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        if self._pending is None:
            return
        new, self._pending = self._pending, None
        if new == self.values:
            return
        self.values = new
        self.config = Config.from_values(new)
        self.apply_config(self.config)
        changed = ", ".join(p.name for p in params)
        self.get_logger().info(f"parameters changed: {changed}")

    def check_values(self, values: Mapping[str, Value]) -> None:
        """Extra node-specific validation of a whole new set of values (raise ConfigError)."""

    def apply_config(self, config: Config) -> None:
        """Rebuild the node's core objects after a validated runtime change."""

    # ---- topics -----------------------------------------------------------------------------
    def data_publisher(self, msg_type: Any, topic: str) -> Any:
        """A publisher of a data topic (data QoS), counted by :meth:`unmatched_publishers`."""
        pub = self.create_publisher(msg_type, topic, data_qos())
        self._data_publishers.append((topic, pub))
        return pub

    def unmatched_publishers(self) -> list[str]:
        """Data topics with fewer matched subscriptions than ``timing.wait_subscribers``."""
        want = int(self.timing("wait_subscribers"))
        out = []
        for topic, pub in self._data_publishers:
            n = pub.get_subscription_count()
            if n < want:
                out.append(f"{topic} subscribers {n}/{want}")
        return out

    # ---- inputs -----------------------------------------------------------------------------
    def accept_drive_state(self, msg: JointState, gate: StampGate) -> tuple[int, Gate] | None:
        """Validate one drive/state message (fields, then stamp); drop and count it if it is bad.

        Returns:
            (stamp [ns], verdict OK or RESTART) for a usable sample, else None (already rejected).
        """
        reason = check_joint_state(msg, DRIVE_STATE_FIELDS)
        if reason is not None:
            self.reject("drive/state", reason)
            return None
        stamp = stamp_of(msg)
        verdict = gate.check(stamp)
        if verdict is Gate.PAST or verdict is Gate.FUTURE:
            self.reject("drive/state", f"{verdict.value}: stamp {stamp} ns, newest accepted {gate.last_ns} ns")
            return None
        return stamp, verdict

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

    def maybe_publish_diagnostics(self, now_ns: int | None = None) -> None:
        """Publish diagnostics if a diagnostics period has passed (cheap otherwise)."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        if now - self._diag_last_ns < self.timing("diagnostics_period") * NS_PER_S:
            return
        span = (now - self._diag_last_ns) / NS_PER_S
        rate = (self.samples - self._diag_last_samples) / span if span > 0 else 0.0
        self._diag_last_ns, self._diag_last_samples = now, self.samples
        level, message = self.status()
        kv: dict[str, str] = {"achieved_rate_hz": f"{rate:.1f}", "samples": str(self.samples)}
        for name, s in self.stats.items():
            w = s.window()
            for q in ("p50", "p99", "max"):
                kv[f"{name}_{q}_us"] = f"{w[q] * 1e6:.1f}"
            s.roll()
        kv["rejected_messages"] = str(sum(self.rejected.values()))
        for key, value in sorted(self.counters.items()):
            kv[key] = str(value)
        kv.update(self.extra_values())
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
        for name, s in self.stats.items():
            out[name + "_s"] = {k: (v if k == "n" else float(f"{v:.3e}")) for k, v in s.run().items()}
        out["rejected"] = dict(self.rejected)
        out["counters"] = dict(self.counters)
        out.update(self.extra_values())
        return out

    def print_report(self) -> None:
        """Print the timing statistics: one readable line per statistic and one JSON line."""
        rep = self.timing_report()
        lines = [f"[{self.get_name()}] timing: {rep['samples']} samples in {rep['wall_s']} s"]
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
        print(TIMING_JSON + json.dumps(rep, sort_keys=True, default=str), flush=True)

    # ---- the loop ---------------------------------------------------------------------------
    def loop(self, executor: Any, stop: StopFlag) -> int:
        """Run until stopped; return the exit code (subclasses override)."""
        while not stop:
            executor.spin_once(timeout_sec=0.1)
            self.maybe_publish_diagnostics()
        return 0


def spin_batch(executor: Any, timeout_s: float) -> None:
    """Run every callback that becomes ready within ``timeout_s`` [s], then return.

    With the EventsExecutor the whole batch runs in C++ (one call instead of one ``spin_once``
    round trip through Python per message). A stop signal is seen within ``timeout_s``.
    """
    executor.spin_until_future_complete(Future(), timeout_sec=timeout_s)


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
    prio = int(node.timing("rt_priority"))
    if prio <= 0 or not hasattr(os, "sched_setscheduler"):
        return
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(prio))
    except (OSError, ValueError) as exc:
        node.get_logger().warning(f"timing.rt_priority = {prio}: cannot set SCHED_FIFO ({exc}); ordinary scheduling")
        return
    node.get_logger().info(f"SCHED_FIFO priority {prio} for every thread")


def run_node(name: str, factory: Callable[[], ServoNode], argv: list[str] | None = None) -> int:
    """Process entry point of a node: init, build, loop, report, shut down; return the exit code."""
    args = sys.argv if argv is None else argv
    stop = StopFlag()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, stop.set)
    signal.signal(signal.SIGTERM, stop.set)
    follow_supervisor()
    node: ServoNode | None = None
    executor: Any = None
    code = 0
    try:
        node = factory()
        stop_timeout = float(node.timing("stop_timeout"))
        if node.WATCHDOG_FROM_STOP:
            stop.watchdog_s = stop_timeout
        executor = make_executor(node.EXECUTOR)
        executor.add_node(node)
        apply_rt_priority(node)
        # Move everything allocated so far (rclpy, numpy, scipy: ~10^5 objects) out of the
        # collector's reach: a full collection then costs microseconds, not a 10-50 ms pause.
        gc.collect()
        gc.freeze()
        code = node.loop(executor, stop)
        if not node.WATCHDOG_FROM_STOP:
            arm_stop_watchdog(stop_timeout)
    except ConfigError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
        code = EXIT_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        if node is not None:
            try:
                node.print_report()
            except Exception as exc:
                print(f"{name}: cannot print the timing report: {exc}", file=sys.stderr)
            # The executor lets go of the node's entities before they are destroyed.
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        try_shutdown()
        # A repeated SIGINT/SIGTERM during interpreter teardown must not turn exit 0 into -2:
        # Python resets its own handlers to the default at finalisation, but keeps SIG_IGN.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return code


def shed_backlog(node: ServoNode, first: int, newest: int, max_lag: int | None) -> int:
    """First sample a real-time follower still publishes: at most ``max_lag`` behind ``newest``.

    ``first`` is the next sample it would publish; the samples it skips are counted as
    ``skipped_samples``. ``max_lag`` None (lock-step) sheds nothing.
    """
    if max_lag is None or newest - max_lag <= first:
        return first
    node.count("skipped_samples", newest - max_lag - first)
    return newest - max_lag


def trajectory_of(config: Config) -> Trajectory:
    """Reference samples of the run (the same call as the offline engine)."""
    return sample(config.reference, config.friction.vs, config.control.dt_s)


def wait_log(node: ServoNode, what: list[str], last_ns: int, period_s: float) -> int:
    """Log what the node waits for every ``period_s``; return the new last-log time [ns]."""
    now = time.monotonic_ns()
    if what and now - last_ns >= period_s * NS_PER_S:
        node.get_logger().info("waiting for " + "; ".join(what))
        return now
    return last_ns

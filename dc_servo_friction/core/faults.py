"""Deterministic fault injection: the closed loop of the real-time ROS system, offline, with faults.

The loop is the offline engine's (:mod:`dc_servo_friction.core.engine`) with the drive node's
real-time command path in between: the drive takes its command for [t_k, t_k+1] from
:class:`~dc_servo_friction.core.timing.CommandLatch` (in time, held after a deadline miss, 0 V once
the newest command is older than ``timing.command_timeout``: the safe state), exactly as the drive
node does, and reports the voltage it applied over the period that ended at each sample, which the
controller's compensation uses (``applied`` of
:meth:`~dc_servo_friction.core.controller.PositionController.step`). Without faults the run equals
the offline engine sample for sample.

Fault kinds (:data:`~dc_servo_friction.core.names.FAULT_KINDS`), each over samples
round(T/dt) <= k < round((T+D)/dt):

* ``stall@T:D``: the controller is frozen: it neither receives states nor sends commands. The first
  sample it receives afterwards is the present one; after a gap longer than the command timeout
  it resumes from the present state (:func:`~dc_servo_friction.core.resume.resumes_after`), as the
  node does.
* ``drop@T:D``: every command sent is lost on the way to the drive.
* ``delay@T:D:L``: every command sent arrives L seconds late (it is taken at the first tick after
  its arrival, if nothing newer came first).
* ``block@T:D``: the drive is blocked (a second publisher on ``drive/command``): 0 V.

This loop is plain Python over the same core objects as the engine and the nodes (the engine's
compiled loop has no fault path).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dc_servo_friction.core.controller import PositionController
from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.engine import SIGNALS, RunResult, gain_for
from dc_servo_friction.core.names import FAULT_KINDS
from dc_servo_friction.core.noload import NoLoadLoop
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import sample
from dc_servo_friction.core.resume import resumes_after
from dc_servo_friction.core.timing import CommandLatch, Verdict

#: Window after the end of a fault over which the post-fault metrics are taken [s].
POST_FAULT_WINDOW_S = 1.0


@dataclass(frozen=True)
class Fault:
    """One injected fault.

    Attributes:
        kind: One of :data:`~dc_servo_friction.core.names.FAULT_KINDS`.
        start_s: Start T [s] (sample time).
        duration_s: Duration D [s].
        delay_s: Extra transport delay of each command [s] (``delay`` only).
    """

    kind: str
    start_s: float
    duration_s: float
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        """Validate kind, times and delay."""
        if self.kind not in FAULT_KINDS:
            msg = f"fault kind {self.kind!r} is not allowed: expected one of {', '.join(FAULT_KINDS)}"
            raise ValueError(msg)
        for name in ("start_s", "duration_s", "delay_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                msg = f"fault {name} = {value!r} is out of range: expected a finite time >= 0 s"
                raise ValueError(msg)
        if (self.kind == "delay") != (self.delay_s > 0.0):
            msg = "fault delay: a delay L > 0 s is needed for kind delay (delay@T:D:L) and only there"
            raise ValueError(msg)

    @property
    def end_s(self) -> float:
        """End T + D [s]."""
        return self.start_s + self.duration_s

    def samples(self, dt_s: float) -> range:
        """The samples k the fault covers."""
        return range(round(self.start_s / dt_s), round(self.end_s / dt_s))

    def describe(self) -> str:
        """The fault in the syntax of ``--fault``."""
        tail = f":{self.delay_s:g}" if self.kind == "delay" else ""
        return f"{self.kind}@{self.start_s:g}:{self.duration_s:g}{tail}"


def parse_fault(text: str) -> Fault:
    """Parse ``KIND@T:D`` (``delay@T:D:L``), times in seconds.

    Raises:
        ValueError: The text is not a fault, with what is expected.
    """
    kind, at, times = text.strip().partition("@")
    parts = times.split(":")
    expected = f"expected KIND@T:D (or delay@T:D:L) in seconds, KIND one of {', '.join(FAULT_KINDS)}"
    if not at or len(parts) not in (2, 3):
        msg = f"fault {text!r}: {expected}"
        raise ValueError(msg)
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        msg = f"fault {text!r}: {expected}"
        raise ValueError(msg) from None
    return Fault(kind, numbers[0], numbers[1], numbers[2] if len(numbers) == 3 else 0.0)


class FaultPlan:
    """Which fault is active at each sample of a run of ``n`` samples."""

    def __init__(self, faults: Sequence[Fault], n: int, dt_s: float) -> None:
        """Tabulate the faults over samples 0..n-1 at period dt_s [s]."""
        self.stalled = np.zeros(n, dtype=bool)
        self.dropped = np.zeros(n, dtype=bool)
        self.blocked = np.zeros(n, dtype=bool)
        self.delay = np.zeros(n, dtype=np.int64)
        for f in faults:
            r = f.samples(dt_s)
            window = slice(min(r.start, n), min(r.stop, n))
            if f.kind == "stall":
                self.stalled[window] = True
            elif f.kind == "drop":
                self.dropped[window] = True
            elif f.kind == "block":
                self.blocked[window] = True
            else:
                self.delay[window] = np.maximum(self.delay[window], math.ceil(f.delay_s / dt_s - 1e-9))


def simulate_faults(
    config: Config,
    faults: Sequence[Fault],
    command_timeout_s: float,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Run the closed loop with the real-time drive's command path and ``faults`` injected.

    Args:
        config: Validated configuration.
        faults: Faults to inject (may overlap).
        command_timeout_s: ``timing.command_timeout`` of the drive [s].
        progress: Called with the completed fraction (0..1) about ten times per run.

    Returns:
        The engine's signals plus ``applied_voltage`` (what the drive applied over [t_k, t_k+1],
        [V]) and ``answered`` (1 where the controller answered sample k). ``voltage``, ``u_ctrl``,
        ``u_comp`` are NaN and ``error`` is theta_ref - theta where the controller did not run.
        ``meta["faults"]`` lists the faults, ``meta["safe_ticks"]`` counts ticks at 0 V.
    """
    dt = config.control.dt_s
    traj = sample(config.reference, config.friction.vs, dt)
    decision = gain_for(config)
    drive = DcDrive(config.drive, config.friction, dt)
    model = NoLoadLoop(config, decision.kp)
    ctrl = PositionController.guarded(config, decision)
    latch = CommandLatch(dt, command_timeout_s)
    uses_model = ctrl.mode == "model_following"
    n = len(traj)
    plan = FaultPlan(faults, n, dt)
    refs = traj.position.tolist()
    cols = {name: np.full(n, math.nan) for name in _COLUMNS}
    in_flight: dict[int, list[tuple[int, float]]] = {}  # tick of arrival -> (sample answered, voltage)
    last_k = -1  # newest sample the controller received
    safe_ticks = 0
    every = max(1, n // 10)
    start = time.perf_counter()
    for k in range(n):
        r = refs[k]
        m = model.step(r)
        ms = m.state
        th, w, i, applied = drive.theta, drive.omega, drive.current, drive.applied_voltage
        for answered, u in in_flight.pop(k, ()):
            latch.offer(answered, u)
        u_drive, verdict = latch.latch(k, bool(plan.blocked[k]))
        safe_ticks += verdict in (Verdict.SAFE, Verdict.BLOCKED)
        drive.step(u_drive)
        row = cols
        if not plan.stalled[k]:
            mw, mi = (ms.omega, ms.current) if uses_model else (None, None)
            if resumes_after(last_k, k, dt, command_timeout_s):
                ctrl.resume(r, th, w, i, applied, mw, mi)
            out = ctrl.step(r, th, w, i, mw, mi, applied=applied)
            last_k = k
            if not plan.dropped[k]:
                in_flight.setdefault(k + 1 + int(plan.delay[k]), []).append((k, out.voltage))
            row["voltage"][k], row["u_ctrl"][k], row["u_comp"][k] = out.voltage, out.u_ctrl, out.u_comp
            row["answered"][k] = 1.0
            saturated = out.saturated
        else:
            row["answered"][k] = 0.0
            saturated = False
        row["error"][k] = r - th
        sat = saturated or drive.voltage_saturated or drive.current_saturated
        for name, value in (
            ("theta", th),
            ("omega", w),
            ("current", i),
            ("model_theta", ms.theta),
            ("model_omega", ms.omega),
            ("model_current", ms.current),
            ("model_voltage", m.voltage),
            ("friction_torque", drive.friction_torque),
            ("saturated", 1.0 if sat else 0.0),
            ("applied_voltage", drive.applied_voltage),
        ):
            row[name][k] = value
        if progress is not None and (k + 1) % every == 0 and k + 1 < n:
            progress((k + 1) / n)
    wall = time.perf_counter() - start
    if progress is not None:
        progress(1.0)
    signals = dict(cols)
    signals["t"] = traj.t.copy()
    signals["reference"] = traj.position.copy()
    signals["reference_velocity"] = traj.velocity.copy()
    meta: dict[str, object] = {"faults": [f.describe() for f in faults], "safe_ticks": safe_ticks}
    return RunResult(config, decision, signals, wall, meta)


#: Recorded per-sample columns of :func:`simulate_faults`: the engine's (the trajectory gives t and the
#: reference) and what the drive applied and whether the controller answered.
_COLUMNS = (
    *(name for name in SIGNALS if name not in {"t", "reference", "reference_velocity"}),
    "applied_voltage",
    "answered",
)


def post_fault_metrics(result: RunResult, faults: Sequence[Fault]) -> dict[str, float]:
    """Largest |applied voltage| and |error| over the window after the last fault ends.

    Returns:
        ``post_fault_max_voltage_v`` (max |u_A applied| over (T+D, T+D+1 s]),
        ``post_fault_max_command_v`` (max |command| answered in that window),
        ``post_fault_max_error_rad`` (max |theta_ref - theta| there) and
        ``fault_end_error_rad`` (|theta_ref - theta| at the last sample of the fault).
        NaN when there is no fault or the window lies beyond the run.
    """
    nan = math.nan
    keys = ("post_fault_max_voltage_v", "post_fault_max_command_v", "post_fault_max_error_rad", "fault_end_error_rad")
    if not faults:
        return dict.fromkeys(keys, nan)
    dt = result.config.control.dt_s
    end = max(f.samples(dt).stop for f in faults)
    sig = result.signals
    n = sig["t"].size
    window = slice(end, min(n, end + round(POST_FAULT_WINDOW_S / dt)))
    if end < 1 or end >= n:
        return dict.fromkeys(keys, nan)
    err = np.abs(sig["reference"] - sig["theta"])
    cmd = sig["voltage"][window]
    cmd = cmd[np.isfinite(cmd)]
    return {
        "post_fault_max_voltage_v": float(np.max(np.abs(sig["applied_voltage"][window]))),
        "post_fault_max_command_v": float(np.max(np.abs(cmd))) if cmd.size else nan,
        "post_fault_max_error_rad": float(np.max(err[window])),
        "fault_end_error_rad": float(err[end - 1]),
    }

"""Offline closed-loop engine: drive + no-load model + controller in one process.

Sampling and hold semantics (identical to the ROS system in both timing modes):

* at t_k = k dt the drive is sampled (theta_k, omega_k, i_k) and the reference gives r_k;
* the no-load loop produces its sample k (theta_0, omega_0, i_A0) and u_A0,k;
* the controller computes u_k from sample k;
* the drive integrates [t_k, t_{k+1}] with u_{k-1} held (zero-order hold, one period of
  computation delay), so a command has a whole period to arrive.

This is the one place that wires the core together; the nodes split the same steps across
processes and a lock-step ROS run reproduces this engine sample for sample.

Two backends run the same kernels (:mod:`dc_servo_friction.core.kernel`): ``python`` steps the
classes the nodes use (DcDrive, NoLoadLoop, PositionController), ``compiled`` runs the kernels in
one numba loop (:mod:`dc_servo_friction.core.compiled`); both give the same samples.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from dc_servo_friction.core import jit
from dc_servo_friction.core.compiled import ROW as _ROW
from dc_servo_friction.core.controller import PositionController
from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.guard import guard
from dc_servo_friction.core.loop import loop_key
from dc_servo_friction.core.names import ENGINE_BACKENDS
from dc_servo_friction.core.noload import NoLoadLoop
from dc_servo_friction.core.params import Config, FrictionParams
from dc_servo_friction.core.reference import Trajectory, sample
from dc_servo_friction.core.schedule import GainDecision, gain_possible, requested_gain, schedule_gain, scheduled_kp

#: Names and units of the recorded signals (one value per sample).
SIGNALS: dict[str, str] = {
    "t": "s",
    "reference": "rad",
    "reference_velocity": "rad/s",
    "theta": "rad",
    "omega": "rad/s",
    "current": "A",
    "voltage": "V",
    "u_ctrl": "V",
    "u_comp": "V",
    "error": "rad",
    "model_theta": "rad",
    "model_omega": "rad/s",
    "model_current": "A",
    "model_voltage": "V",
    "friction_torque": "N*m",
    "saturated": "1",
}


@dataclass
class RunResult:
    """Signals of one run (arrays of equal length, units in :data:`SIGNALS`) and its context."""

    config: Config
    gain: GainDecision
    signals: dict[str, np.ndarray]
    wall_time_s: float
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def sim_time_s(self) -> float:
        """Simulated time [s]: number of periods times the period."""
        return float(self.signals["t"].size) * self.config.control.dt_s

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf


def scale_of(config: Config) -> float:
    """Reference order of magnitude x_d [rad] used by the gain schedule (eq. 11)."""
    return config.reference.amplitude


def gain_for(config: Config) -> GainDecision:
    """Schedule Kp for this configuration's reference (eq. 11), then guard the whole loop (:func:`.guard.guard`)."""
    return guard(config, _schedule_gain(config.nominal_drive, config.control, scale_of(config)))


@functools.lru_cache(maxsize=64)
def decision_inputs(config: Config) -> tuple[Config, float]:
    """What :func:`gain_for`'s gain, filter and loop check depend on: the loop and the scheduled Kp [V/rad].

    Two configurations with equal inputs get the same decision from the guard's cache, without a
    whole-loop check; a live change whose inputs differ needs one (nodes.offloop, core.switch).

    Raises:
        ConfigError: The schedule refuses the gain (``control.stability_policy = refuse``).
    """
    return loop_key(config), scheduled_kp(config.nominal_drive, config.control, scale_of(config))


def positive_gain(config: Config) -> bool:
    """Whether :func:`decision_inputs`' scheduled Kp is positive, without the margin search of a new loop.

    A live change of the loop asks this inside its callback (the one refusal that cannot wait); the
    search and the whole-loop check then run off the loop (nodes.offloop).
    """
    positive_request = requested_gain(config.control, scale_of(config)) > 0.0
    return positive_request and gain_possible(config.nominal_drive, config.control)


# The margin search costs far more than a compiled run; sweeps and mode comparisons repeat it with
# the same (frozen, hashable) arguments, and its result is a frozen dataclass.
_schedule_gain = functools.lru_cache(maxsize=256)(schedule_gain)


def default_backend() -> str:
    """``compiled`` if numba is installed, else ``python``."""
    return "compiled" if jit.available() else "python"


def simulate(
    config: Config,
    progress: Callable[[float], None] | None = None,
    trajectory: Trajectory | None = None,
    plant_friction: FrictionParams | None = None,
    backend: str | None = None,
) -> RunResult:
    """Run one closed-loop experiment.

    Args:
        config: Validated configuration.
        progress: Called with the completed fraction (0..1) about ten times per run.
        trajectory: Reference samples (default: sampled from ``config.reference``).
        plant_friction: The real drive's friction if it differs from ``config.friction``, which
            then is only what the model-based baseline believes (robustness studies).
        backend: ``compiled`` or ``python`` (:data:`~dc_servo_friction.core.names.ENGINE_BACKENDS`;
            default :func:`default_backend`).
    """
    backend = default_backend() if backend is None else backend
    if backend not in ENGINE_BACKENDS:
        msg = f"backend = {backend!r} is not allowed: expected one of {', '.join(ENGINE_BACKENDS)}"
        raise ValueError(msg)
    dt = config.control.dt_s
    traj = trajectory if trajectory is not None else sample(config.reference, config.friction.vs, dt)
    decision = gain_for(config)
    drive = DcDrive(config.drive, config.friction if plant_friction is None else plant_friction, dt)
    model = NoLoadLoop(config, decision.kp)
    ctrl = PositionController.guarded(config, decision)
    n = len(traj)
    meta: dict[str, object] = {"backend": backend}
    if backend == "compiled":
        from dc_servo_friction.core import compiled

        def chunk_done(done: int) -> None:
            if progress is not None:
                progress(done / n)

        table, wall = compiled.run(
            traj.position, drive, model, ctrl, chunks=10 if progress else 1, after_chunk=chunk_done
        )
        started = compiled.startup()
        if started is not None:
            meta.update(jit_startup_s=started.seconds, jit_cache_hit=started.cache_hit)
    else:
        table, wall = _python_loop(traj.position.tolist(), drive, model, ctrl, progress)
    if progress is not None:
        progress(1.0)
    # The compiled loop's table is column-major: its columns are contiguous and taken as they are.
    signals = {name: np.ascontiguousarray(table[:, j]) for j, name in enumerate(_ROW)}
    signals["t"] = traj.t.copy()
    signals["reference"] = traj.position.copy()
    signals["reference_velocity"] = traj.velocity.copy()
    return RunResult(config, decision, signals, wall, meta)


def _python_loop(
    refs: list[float],
    drive: DcDrive,
    model: NoLoadLoop,
    ctrl: PositionController,
    progress: Callable[[float], None] | None,
) -> tuple[np.ndarray, float]:
    """The closed loop over the classes (the nodes' code path); returns (rows as in ``ROW``, wall time [s])."""
    uses_model = ctrl.mode == "model_following"
    n = len(refs)
    rows: list[tuple[float, ...]] = []
    append = rows.append
    pending = 0.0
    every = max(1, n // 10)
    start = time.perf_counter()
    for k in range(n):
        r = refs[k]
        m = model.step(r)
        ms = m.state
        th, w, i = drive.theta, drive.omega, drive.current
        out = ctrl.step(r, th, w, i, ms.omega, ms.current) if uses_model else ctrl.step(r, th, w, i)
        drive.step(pending)
        pending = out.voltage
        # Friction and saturation of the period that ends at sample k+1 are reported at sample k.
        sat = out.saturated or drive.voltage_saturated or drive.current_saturated
        append(
            (
                th,
                w,
                i,
                out.voltage,
                out.u_ctrl,
                out.u_comp,
                out.error,
                ms.theta,
                ms.omega,
                ms.current,
                m.voltage,
                drive.friction_torque,
                1.0 if sat else 0.0,
            )
        )
        if progress is not None and (k + 1) % every == 0 and k + 1 < n:
            progress((k + 1) / n)
    wall = time.perf_counter() - start
    return np.asarray(rows, dtype=float).reshape(n, len(_ROW)), wall


def with_overrides(config: Config, **groups: dict[str, object]) -> Config:
    """Return a copy of config with fields of groups replaced, e.g. ``compensation={'mode': 'none'}``."""
    changes = {name: replace(getattr(config, name), **values) for name, values in groups.items()}
    return replace(config, **changes)

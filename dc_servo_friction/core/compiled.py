"""The offline engine's compiled closed loop: the kernels of drive, no-load loop and controller in one loop.

:func:`closed_loop` wires the same kernels the classes call (:func:`~dc_servo_friction.core.drive.drive_step`,
:func:`~dc_servo_friction.core.controller.controller_step`) in the engine's order (see
:mod:`dc_servo_friction.core.engine`), with every state in float64 arrays so that the loop can run
in chunks. :func:`run` compiles it once per process (loaded from numba's disk cache after the first
compile on a machine) and records what that start-up cost.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from dc_servo_friction.core.controller import PositionController, controller_step
from dc_servo_friction.core.drive import DcDrive, drive_step
from dc_servo_friction.core.noload import NoLoadLoop

#: Columns of the row :func:`closed_loop` writes per sample (the engine's recorded signals).
ROW: tuple[str, ...] = (
    "theta",
    "omega",
    "current",
    "voltage",
    "u_ctrl",
    "u_comp",
    "error",
    "model_theta",
    "model_omega",
    "model_current",
    "model_voltage",
    "friction_torque",
    "saturated",
)

FloatArray = npt.NDArray[np.float64]
#: The arguments of :func:`controller_step` before the signals: k, kq, kl, cb, ca, cs, s.
ControllerArgs = tuple[
    tuple[float, ...], tuple[float, ...], tuple[float, ...], FloatArray, FloatArray, FloatArray, FloatArray
]


def closed_loop(  # noqa: PLR0917 - a compiled function takes its vectors positionally
    refs: FloatArray,
    k0: int,
    k1: int,
    uses_model: bool,
    kd: tuple[float, ...],
    ps: FloatArray,
    kdm: tuple[float, ...],
    ms: FloatArray,
    ctrl: ControllerArgs,
    model: ControllerArgs,
    rows: FloatArray,
) -> None:
    """Run samples k0..k1-1; drive and model states (theta, omega, i_A, z, pending u) are updated in place.

    ``ctrl`` and ``model`` are the arguments of :func:`controller_step` before the signals (k, kq,
    kl, cb, ca, cs, s) of the controller and of the no-load loop's controller.
    """
    kc, kq, kl, cb, ca, cs, s = ctrl
    kcm, kqm, klm, cbm, cam, csm, sm = model
    for k in range(k0, k1):
        r = refs[k]
        # The no-load loop (NoLoadLoop.step): sample, command from it, plant advanced with the previous command.
        mth, mw, mi = ms[0], ms[1], ms[2]
        mu = controller_step(kcm, kqm, klm, cbm, cam, csm, sm, r, mth, mw, mi, 0.0, 0.0, False)[0]
        mnext = drive_step(kdm, mth, mw, mi, ms[3], ms[4])
        ms[0], ms[1], ms[2], ms[3], ms[4] = mnext[0], mnext[1], mnext[2], mnext[3], mu
        # The drive: sample k, command u_k from it, the period [t_k, t_k+1] with u_{k-1} held.
        th, w, i = ps[0], ps[1], ps[2]
        u, u_ctrl, u_comp, error, sat, _ = controller_step(kc, kq, kl, cb, ca, cs, s, r, th, w, i, mw, mi, uses_model)
        nxt = drive_step(kd, th, w, i, ps[3], ps[4])
        ps[0], ps[1], ps[2], ps[3], ps[4] = nxt[0], nxt[1], nxt[2], nxt[3], u
        row = rows[k]
        row[0], row[1], row[2], row[3], row[4], row[5], row[6] = th, w, i, u, u_ctrl, u_comp, error
        row[7], row[8], row[9], row[10], row[11] = mth, mw, mi, mu, nxt[4]
        row[12] = 1.0 if (sat or nxt[6] or nxt[7]) else 0.0


@dataclass
class Startup:
    """What getting the compiled loop ready cost this process.

    Attributes:
        seconds: Wall time of the first call (compile, or load from numba's disk cache) [s].
        cache_hit: True if the machine code came from the disk cache.
    """

    seconds: float
    cache_hit: bool


# The start-up of this process, once the first run has measured it.
_STARTUP: list[Startup] = []


def startup() -> Startup | None:
    """Return this process's start-up cost of the compiled loop (None before the first run)."""
    return _STARTUP[0] if _STARTUP else None


def _controller_args(ctrl: PositionController) -> ControllerArgs:
    tf = ctrl.tf
    return (
        ctrl.coefficients,
        ctrl.q_coefficients,
        ctrl.lugre_coefficients,
        np.array(tf.b, dtype=np.float64),
        np.array(tf.a, dtype=np.float64),
        np.array(tf.state, dtype=np.float64),
        np.array(ctrl.state, dtype=np.float64),
    )


def _drive_state(drive: DcDrive, pending: float) -> FloatArray:
    return np.array([drive.theta, drive.omega, drive.current, drive.z, pending], dtype=np.float64)


@functools.cache
def _loop() -> Any:
    from dc_servo_friction.core.jit import compile_kernel_loop

    return compile_kernel_loop(closed_loop)


def run(
    refs: FloatArray,
    drive: DcDrive,
    model: NoLoadLoop,
    ctrl: PositionController,
    *,
    chunks: int = 1,
    after_chunk: Callable[[int], None] | None = None,
) -> tuple[FloatArray, float]:
    """Run the closed loop from the objects' current states over every reference sample.

    Args:
        refs: theta_ref per sample [rad].
        drive: The plant (its coefficients and state are read, not changed).
        model: The no-load loop (likewise).
        ctrl: The controller (likewise).
        chunks: Number of pieces the run is split into (``after_chunk`` is called after each).
        after_chunk: Called with the number of samples done after each chunk but the last.

    Returns:
        (rows, one per sample, columns :data:`ROW`, in column-major order; wall time of the loop without
        start-up [s]).
    """
    loop = _loop()
    n = int(refs.size)
    # Column-major: each signal's column is contiguous, so the engine takes it without a copy.
    rows = np.empty((n, len(ROW)), dtype=np.float64, order="F")
    ps = _drive_state(drive, 0.0)
    ms = _drive_state(model.plant, model.pending)
    args = (drive.coefficients, ps, model.plant.coefficients, ms, _controller_args(ctrl))
    margs = _controller_args(model.controller)
    uses_model = ctrl.mode == "model_following"
    refs = np.ascontiguousarray(refs, dtype=np.float64)
    if not _STARTUP:
        from dc_servo_friction.core.jit import cache_stats

        t0 = time.perf_counter()
        loop(refs, 0, 0, uses_model, *args, margs, rows)  # compiles, or loads the disk cache
        _STARTUP.append(Startup(time.perf_counter() - t0, cache_stats(loop)[0] > 0))
    edges = np.linspace(0, n, max(1, chunks) + 1).astype(int)
    start = time.perf_counter()
    for j in range(edges.size - 1):
        loop(refs, int(edges[j]), int(edges[j + 1]), uses_model, *args, margs, rows)
        if after_chunk is not None and j + 2 < edges.size:
            after_chunk(int(edges[j + 1]))
    return rows, time.perf_counter() - start

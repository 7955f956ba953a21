"""Tracking metrics of one run, computed from sampled signals (offline engine or a recorded bag).

All inputs are equal-length arrays sampled at the control instants; every metric states its unit.
Signals read from a bag may hold NaN where a topic had no message for a sample: RMS, max and
mean values use the finite samples only, fractions count over all samples.

Chatter: the voltage's sample-to-sample change du_k = u_k - u_{k-1} [V]. A compensation that rings
(an observer near its stability edge, or excited at the presliding resonance sqrt(sigma0 / J))
lowers the RMS error while the command jumps by volts every period; such a result is not an
improvement. ``voltage_chatter_v`` is the RMS of du, ``voltage_chatter_fraction`` the share of
steps with |du| > :data:`CHATTER_STEP_V`, and a run is *chattering* when its
``voltage_chatter_v`` exceeds :data:`CHATTER_LIMIT_V`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

#: A voltage step |u_k - u_{k-1}| above this counts toward ``voltage_chatter_fraction`` [V] (about 1 % of 24 V).
CHATTER_STEP_V = 0.25
#: A run whose RMS voltage step exceeds this is chattering [V]; no headline figure may exceed it.
CHATTER_LIMIT_V = 0.1


@dataclass(frozen=True)
class Metrics:
    """Summary of one run.

    Attributes:
        rms_error_rad: RMS of theta_ref - theta [rad].
        max_error_rad: Max |theta_ref - theta| [rad].
        final_error_rad: |theta_ref - theta| at the last sample [rad].
        model_rms_error_rad: RMS of theta - theta_0, deviation from the no-load model [rad].
        model_tracking_rms_rad: RMS of theta_ref - theta_0, the no-load model's own error [rad].
        stuck_fraction: Fraction of samples with |omega| < stuck_velocity while |omega_ref| >= it.
        saturated_fraction: Fraction of samples at the voltage limit (or flagged saturated).
        compensation_rms_v: RMS of u_comp [V].
        voltage_rms_v: RMS of u_A [V].
        samples: Number of samples.
        duration_s: Samples times the period [s] (NaN if the period is unknown).
        stuck_time_s: Time stuck [s] (stuck_fraction * duration_s).
        saturated_time_s: Time at a voltage or current limit [s].
        model_max_error_rad: Max |theta - theta_0| [rad].
        compensation_max_v: Max |u_comp| [V].
        compensation_mean_abs_v: Mean |u_comp| [V] (the compensation's effort in the L1 sense).
        voltage_max_v: Max |u_A| [V].
        voltage_chatter_v: RMS of the sample-to-sample voltage change u_k - u_{k-1} [V].
        voltage_chatter_fraction: Share of voltage steps with |u_k - u_{k-1}| > CHATTER_STEP_V.
    """

    rms_error_rad: float
    max_error_rad: float
    final_error_rad: float
    model_rms_error_rad: float
    model_tracking_rms_rad: float
    stuck_fraction: float
    saturated_fraction: float
    compensation_rms_v: float
    voltage_rms_v: float
    samples: int
    duration_s: float = math.nan
    stuck_time_s: float = math.nan
    saturated_time_s: float = math.nan
    model_max_error_rad: float = math.nan
    compensation_max_v: float = math.nan
    compensation_mean_abs_v: float = math.nan
    voltage_max_v: float = math.nan
    voltage_chatter_v: float = math.nan
    voltage_chatter_fraction: float = math.nan

    @property
    def chattering(self) -> bool:
        """True if the RMS voltage step exceeds :data:`CHATTER_LIMIT_V` (False when unknown)."""
        return is_chattering(self.voltage_chatter_v)

    def as_dict(self) -> dict[str, float | int]:
        """Plain dict for JSON."""
        return asdict(self)


def ratio_vs_none(none_error: float, error: float) -> float:
    """Improvement of a run over the ``none`` (uncompensated) run: ``none_error / error`` (higher is better).

    Both errors in the same unit (e.g. RMS tracking error [rad]); NaN if ``error`` is not > 0.
    """
    return none_error / error if error > 0 else math.nan


def is_chattering(voltage_chatter_v: float) -> bool:
    """True if an RMS voltage step [V] exceeds :data:`CHATTER_LIMIT_V` (False for NaN: unknown)."""
    return voltage_chatter_v > CHATTER_LIMIT_V


def _finite(x: np.ndarray) -> np.ndarray:
    arr: np.ndarray = np.asarray(x, float)
    out: np.ndarray = arr[np.isfinite(arr)]
    return out


def _rms(x: np.ndarray) -> float:
    x = _finite(x)
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _max_abs(x: np.ndarray) -> float:
    x = _finite(x)
    return float(np.max(np.abs(x))) if x.size else math.nan


def _mean_abs(x: np.ndarray) -> float:
    x = _finite(x)
    return float(np.mean(np.abs(x))) if x.size else math.nan


def chatter(voltage: np.ndarray) -> tuple[float, float]:
    """Return (RMS of u_k - u_{k-1} [V], share of |u_k - u_{k-1}| > CHATTER_STEP_V) over the finite steps."""
    du = _finite(np.diff(np.asarray(voltage, float)))
    if not du.size:
        return math.nan, math.nan
    return float(np.sqrt(np.mean(np.square(du)))), float(np.mean(np.abs(du) > CHATTER_STEP_V))


def _period(signals: Mapping[str, np.ndarray], dt_s: float | None) -> float:
    if dt_s is not None:
        return float(dt_s)
    t = signals.get("t")
    if t is not None and np.asarray(t).size > 1:
        return float(np.median(np.diff(np.asarray(t, float))))
    return math.nan


def compute(
    signals: Mapping[str, np.ndarray],
    stuck_velocity: float,
    voltage_limit: float | None = None,
    *,
    current_limit: float | None = None,
    dt_s: float | None = None,
) -> Metrics:
    """Compute :class:`Metrics` from signals named as in :data:`dc_servo_friction.core.engine.SIGNALS`.

    Required: ``reference``, ``theta``, ``omega``, ``reference_velocity``. Optional:
    ``model_theta``, ``u_comp``, ``voltage``, ``current``, ``saturated``, ``t``; a missing one gives
    NaN (or 0 for saturation). When no ``saturated`` signal is given, samples with
    |u| >= 0.999 * ``voltage_limit`` [V] or |i| >= 0.999 * ``current_limit`` [A] count as
    saturated. ``dt_s`` [s] is the sample period (default: the median step of ``t``).
    """
    ref = np.asarray(signals["reference"], float)
    theta = np.asarray(signals["theta"], float)
    err = ref - theta
    omega = np.asarray(signals["omega"], float)
    wref = np.asarray(signals["reference_velocity"], float)
    moving = np.abs(wref) >= stuck_velocity
    stuck = moving & (np.abs(omega) < stuck_velocity)
    n = int(err.size)
    model = signals.get("model_theta")
    model_rms = _rms(theta - np.asarray(model, float)) if model is not None else math.nan
    model_track = _rms(ref - np.asarray(model, float)) if model is not None else math.nan
    u_comp = signals.get("u_comp")
    voltage = signals.get("voltage")
    current = signals.get("current")
    sat = signals.get("saturated")
    if sat is not None:
        sat_frac = float(np.mean(np.asarray(sat, float) > 0.5)) if n else 0.0
    elif n and (
        (voltage is not None and voltage_limit is not None) or (current is not None and current_limit is not None)
    ):
        flags = np.zeros(n, dtype=bool)
        if voltage is not None and voltage_limit is not None:
            flags |= np.abs(np.asarray(voltage, float)) >= 0.999 * voltage_limit
        if current is not None and current_limit is not None:
            flags |= np.abs(np.asarray(current, float)) >= 0.999 * current_limit
        sat_frac = float(np.mean(flags))
    else:
        sat_frac = 0.0
    finite_err = np.isfinite(err)
    dt = _period(signals, dt_s)
    duration = n * dt if n else 0.0
    stuck_frac = float(np.mean(stuck)) if n else 0.0
    chatter_v, chatter_frac = chatter(voltage) if voltage is not None else (math.nan, math.nan)
    return Metrics(
        rms_error_rad=_rms(err),
        max_error_rad=_max_abs(err) if n else math.nan,
        final_error_rad=float(abs(err[finite_err][-1])) if finite_err.any() else math.nan,
        model_rms_error_rad=model_rms,
        model_tracking_rms_rad=model_track,
        stuck_fraction=stuck_frac,
        saturated_fraction=sat_frac,
        compensation_rms_v=_rms(np.asarray(u_comp, float)) if u_comp is not None else math.nan,
        voltage_rms_v=_rms(np.asarray(voltage, float)) if voltage is not None else math.nan,
        samples=n,
        duration_s=duration,
        stuck_time_s=stuck_frac * duration,
        saturated_time_s=sat_frac * duration,
        model_max_error_rad=_max_abs(theta - np.asarray(model, float)) if model is not None else math.nan,
        compensation_max_v=_max_abs(np.asarray(u_comp, float)) if u_comp is not None else math.nan,
        compensation_mean_abs_v=_mean_abs(np.asarray(u_comp, float)) if u_comp is not None else math.nan,
        voltage_max_v=_max_abs(np.asarray(voltage, float)) if voltage is not None else math.nan,
        voltage_chatter_v=chatter_v,
        voltage_chatter_fraction=chatter_frac,
    )

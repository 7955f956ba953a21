"""Tracking metrics of one run, computed from sampled signals (offline engine or a recorded bag).

All inputs are equal-length arrays sampled at the control instants; every metric states its unit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np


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

    def as_dict(self) -> dict[str, float | int]:
        """Plain dict for JSON."""
        return asdict(self)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def compute(
    signals: Mapping[str, np.ndarray],
    stuck_velocity: float,
    voltage_limit: float | None = None,
) -> Metrics:
    """Compute :class:`Metrics` from signals named as in :data:`dc_servo_friction.core.engine.SIGNALS`.

    Required: ``reference``, ``theta``, ``omega``, ``reference_velocity``. Optional:
    ``model_theta``, ``u_comp``, ``voltage``, ``saturated``; a missing one gives NaN (or 0 for
    saturation). ``voltage_limit`` [V] flags samples with |u| >= 0.999 * limit as saturated when
    no ``saturated`` signal is given.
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
    sat = signals.get("saturated")
    if sat is not None:
        sat_frac = float(np.mean(np.asarray(sat, float) > 0.5)) if n else 0.0
    elif voltage is not None and voltage_limit is not None:
        sat_frac = float(np.mean(np.abs(np.asarray(voltage, float)) >= 0.999 * voltage_limit)) if n else 0.0
    else:
        sat_frac = 0.0
    return Metrics(
        rms_error_rad=_rms(err),
        max_error_rad=float(np.max(np.abs(err))) if n else math.nan,
        final_error_rad=float(abs(err[-1])) if n else math.nan,
        model_rms_error_rad=model_rms,
        model_tracking_rms_rad=model_track,
        stuck_fraction=float(np.mean(stuck)) if n else 0.0,
        saturated_fraction=sat_frac,
        compensation_rms_v=_rms(np.asarray(u_comp, float)) if u_comp is not None else math.nan,
        voltage_rms_v=_rms(np.asarray(voltage, float)) if voltage is not None else math.nan,
        samples=n,
    )

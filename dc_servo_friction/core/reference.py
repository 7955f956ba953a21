"""Reference trajectories theta_ref(t) [rad] and omega_ref(t) [rad/s].

* ``paper``: the worst case of Figs. 2-3, A sin(2 pi f t), two periods, with f = 1/(2 pi) Hz stated
  in the schema's default: vs / (10 * 2 pi * 1e-2 rad) at the paper's vs = 0.1 rad/s, so that at
  A = 1e-2 rad the peak velocity is vs/10 and the velocity reverses in the Stribeck regime. A change
  of ``friction.vs`` does not move it; ``reference.frequency = 0`` derives f from ``friction.vs`` by
  that formula instead.
* ``sine``: A (1 - cos(2 pi f t)), the same shape started at rest.
* ``trapezoid``: per period six equal segments: smooth ramp 0 -> A, hold, ramp A -> -A, hold,
  ramp -A -> 0, hold (holds show stick-slip and steady-state error; ramps have zero velocity
  and acceleration at their ends).
* ``steps``: steps 0 -> A at T/4 and A -> 0 at 3T/4 each period (omega_ref = 0).

:data:`SCALES` is the paper shape at amplitudes 1e-4 ... 1 rad at the same frequency, covering
presliding, the Stribeck regime and full sliding.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dc_servo_friction.core.kernel import check_period
from dc_servo_friction.core.params import ReferenceParams

if TYPE_CHECKING:
    from dc_servo_friction.core.params import Config

#: Amplitude of the paper's reference [rad]; fixes the default frequency.
PAPER_AMPLITUDE_RAD = 1.0e-2
#: Amplitudes of the ``scales`` set [rad].
SCALES = (1.0e-4, 1.0e-3, 1.0e-2, 1.0e-1, 1.0)


def frequency_hz(params: ReferenceParams, vs: float) -> float:
    """Return the reference frequency [Hz]; 0 in the config means vs / (10 * 2 pi * 1e-2 rad)."""
    if params.frequency > 0.0:
        return params.frequency
    return vs / (10.0 * 2.0 * math.pi * PAPER_AMPLITUDE_RAD)


def duration_s(params: ReferenceParams, vs: float) -> float:
    """Return the run length [s]: ``duration`` if set, else ``periods`` / frequency."""
    if params.duration > 0.0:
        return params.duration
    return params.periods / frequency_hz(params, vs)


@dataclass(frozen=True)
class Trajectory:
    """Sampled reference.

    Attributes:
        t: Sample times [s], t_k = k dt.
        position: theta_ref [rad].
        velocity: omega_ref [rad/s].
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray

    def __len__(self) -> int:
        """Number of samples."""
        return int(self.t.size)


def _smooth_ramp(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and d/ds of a 0 -> 1 ramp with zero velocity and acceleration at both ends."""
    two_pi = 2.0 * math.pi
    return s - np.sin(two_pi * s) / two_pi, 1.0 - np.cos(two_pi * s)


def evaluate(params: ReferenceParams, vs: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (theta_ref [rad], omega_ref [rad/s]) at times t [s]."""
    a = params.amplitude
    f = frequency_hz(params, vs)
    w = 2.0 * math.pi * f
    if params.name == "paper":
        return a * np.sin(w * t), a * w * np.cos(w * t)
    if params.name == "sine":
        return a * (1.0 - np.cos(w * t)), a * w * np.sin(w * t)
    period = 1.0 / f
    phase = np.mod(t, period) / period
    if params.name == "steps":
        pos = np.where((phase >= 0.25) & (phase < 0.75), a, 0.0)
        return pos, np.zeros_like(t)
    if params.name == "trapezoid":
        seg = np.minimum((phase * 6.0).astype(int), 5)
        s = phase * 6.0 - seg
        ramp, dramp = _smooth_ramp(s)
        starts = np.array([0.0, a, a, -a, -a, 0.0])
        ends = np.array([a, a, -a, -a, 0.0, 0.0])
        x0, x1 = starts[seg], ends[seg]
        moving = (seg % 2) == 0
        pos = np.where(moving, x0 + (x1 - x0) * ramp, x0)
        vel = np.where(moving, (x1 - x0) * dramp * 6.0 / period, 0.0)
        return pos, vel
    msg = f"reference.name = {params.name!r} is not allowed: expected one of paper, sine, trapezoid, steps"
    raise ValueError(msg)


def sample(params: ReferenceParams, vs: float, dt_s: float) -> Trajectory:
    """Sample the reference at t_k = k dt_s for the run length (last sample at t <= duration)."""
    check_period(dt_s)
    n = math.floor(duration_s(params, vs) / dt_s + 1e-9) + 1
    t = np.arange(n) * dt_s
    pos, vel = evaluate(params, vs, t)
    return Trajectory(t, pos, vel)


def trajectory_of(config: Config) -> Trajectory:
    """Reference samples of the run of ``config`` (the call the offline engine makes too).

    The same trajectory object for equal reference, ``friction.vs`` and period (its arrays are
    never written): a node's runtime parameter set that leaves the reference alone does not
    sample a long reference again.
    """
    return _sampled(config.reference, config.friction.vs, config.control.dt_s)


@functools.lru_cache(maxsize=2)
def _sampled(params: ReferenceParams, vs: float, dt_s: float) -> Trajectory:
    traj = sample(params, vs, dt_s)
    for array in (traj.t, traj.position, traj.velocity):
        array.flags.writeable = False  # shared by every caller of the cache
    return traj


def reference_at(traj: Trajectory, k: int) -> tuple[float, float]:
    """(theta_ref [rad], omega_ref [rad/s]) of sample k; after the last sample the last position is held at rest."""
    n = len(traj)
    if k < n:
        return float(traj.position[k]), float(traj.velocity[k])
    return float(traj.position[n - 1]), 0.0

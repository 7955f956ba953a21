"""The DC servo drive of eq. 4 with LuGre friction (eqs. 1-3) as load torque; also the no-load model.

u_A = R_A i_A + L_A di_A/dt + K_phi omega,  J domega/dt = K_phi i_A - T_load,  dtheta/dt = omega  (4)

with T_load = F (eq. 2) + an optional constant external torque. With friction disabled the same
class is the no-load model of eqs. 5 and 8 (T_load = 0): there is one implementation of the drive.

Integration (per control period, voltage held by a zero-order hold, ``substeps`` sub-steps of h):

* The linear part (theta, omega, i_A) including the viscous and bristle damping
  (alpha2 + sigma1) omega is propagated with its exact matrix exponential, so the no-load drive is
  exact at any step (it matches the transfer function of eq. 5 to rounding).
* The bristle state z takes the exact exponential step of eq. 1 with v frozen at the sub-step's
  start (:func:`~dc_servo_friction.core.lugre.bristle_step`); the remaining friction torque
  sigma0 z_mean + sigma1 (zdot_mean - v) is held over the sub-step. Both parts are stable for any
  h, so the stiff bristle never limits the step; ``substeps`` only sets accuracy
  (sqrt(sigma0/J) = 2236 rad/s presliding resonance at the defaults: 10 sub-steps of 0.1 ms).
* Voltage limit: |u_A| is clamped before it is applied. Current limit: the power stage holds
  |i_A| <= current_limit (ideal current limiter), checked after every sub-step.
* Without friction the drive is linear and its one-step propagation is exact, so it takes a single
  step per period (the current limit is then checked once per period).

One period is the kernel :func:`drive_step` (:mod:`dc_servo_friction.core.kernel`), which the class
calls as plain Python and the offline engine's compiled loop calls compiled.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from dc_servo_friction.core.kernel import check_period, kernel
from dc_servo_friction.core.lugre import bristle_step, stribeck_coefficients, stribeck_g
from dc_servo_friction.core.params import DriveParams, FrictionParams
from dc_servo_friction.core.schema import ConfigError


class DriveSample(NamedTuple):
    """What the drive's transducers give at a sample instant.

    Attributes:
        theta: Shaft position [rad].
        omega: Shaft velocity [rad/s].
        current: Armature current i_A [A].
    """

    theta: float
    omega: float
    current: float


# The matrix exponential is the costly part of a drive's set-up; a sweep over other keys repeats it.
@functools.lru_cache(maxsize=256)
def discretize_linear(
    drive: DriveParams, damping: float, h: float, stiffness: float = 0.0
) -> tuple[tuple[float, ...], ...]:
    """Exact ZOH discretization of the linear drive over h [s].

    State (theta, omega, i_A), inputs (u_A [V], T [N*m]), damping [N*m*s/rad] on omega and
    stiffness [N*m/rad] on theta (a load torque stiffness * theta + damping * omega).
    Returns the 3x5 matrix [Phi | Gamma] as nested tuples of floats.
    """
    a = np.zeros((5, 5))
    a[0, 1] = 1.0
    a[1, 0] = -stiffness / drive.J
    a[1, 1] = -damping / drive.J
    a[1, 2] = drive.K_phi / drive.J
    a[1, 4] = -1.0 / drive.J
    a[2, 1] = -drive.K_phi / drive.L_A
    a[2, 2] = -drive.R_A / drive.L_A
    a[2, 3] = 1.0 / drive.L_A
    m = expm(a * h)
    return tuple(tuple(float(x) for x in row) for row in m[:3, :])


def drive_coefficients(drive: DriveParams, friction: FrictionParams, dt_s: float, substeps: int) -> tuple[float, ...]:
    """Return the constants of :func:`drive_step` (all floats, flags as 0.0 / 1.0) for one period dt_s [s].

    Layout: voltage limit [V], current limit [A], external torque [N*m], friction on, sub-steps,
    h [s], sigma0, sigma1, alpha2, Fc, Fs - Fc, 1 / vs, then rows 0-2 of [Phi | Gamma] without
    column 0 (theta does not feed back, so that column is (1, 0, 0)).
    """
    h = dt_s / substeps
    fr = stribeck_coefficients(friction) if friction.enabled else (0.0, 0.0, 0.0)
    damping = friction.alpha2 + friction.sigma1 if friction.enabled else 0.0
    rows = discretize_linear(drive, damping, h)
    if not all(np.isfinite(row).all() for row in rows):
        # e.g. R_A = 1e300: the matrix exponential overflows and every state would be NaN.
        msg = (
            f"drive: R_A = {drive.R_A:g} ohm, L_A = {drive.L_A:g} H, K_phi = {drive.K_phi:g} N*m/A, "
            f"J = {drive.J:g} kg*m^2 give a non-finite discretised plant at a step of {h:g} s: "
            "expected physical values"
        )
        raise ConfigError(msg)
    return (
        drive.voltage_limit,
        drive.current_limit,
        drive.external_torque,
        1.0 if friction.enabled else 0.0,
        float(substeps),
        h,
        friction.sigma0,
        friction.sigma1,
        friction.alpha2,
        *fr,
        *(x for row in rows for x in row[1:]),
    )


@kernel
def drive_step(  # noqa: PLR0917 - kernels take their floats positionally
    k: tuple[float, ...], th: float, w: float, i: float, z: float, voltage: float
) -> tuple[float, float, float, float, float, float, bool, bool]:
    """Advance the drive one control period with ``voltage`` [V] held (clamped to the limit; NaN -> 0 V).

    Args:
        k: :func:`drive_coefficients`.
        th: theta [rad] at the start of the period.
        w: omega [rad/s].
        i: i_A [A].
        z: Bristle deflection [rad].
        voltage: Commanded voltage [V].

    Returns:
        (theta, omega, i_A, z at the end; mean friction torque over the period [N*m]; applied
        voltage [V]; voltage limit acted; current limit acted).
    """
    (limit, i_max, t_ext, friction_on, substeps, h, sigma0, sigma1, alpha2, fc, dfs, inv_vs,
     p01, p02, gu0, gt0, p11, p12, gu1, gt1, p21, p22, gu2, gt2) = k  # fmt: skip
    if not math.isfinite(voltage):
        voltage = 0.0  # never apply a non-finite voltage: safe state
    u = voltage
    vsat = False
    if u > limit:
        u, vsat = limit, True
    elif u < -limit:
        u, vsat = -limit, True
    n = int(substeps)
    # The voltage is held over the period: its contribution to each sub-step is a constant.
    cu0, cu1, cu2 = gu0 * u, gu1 * u, gu2 * u
    f_sum = 0.0
    isat = False
    if friction_on > 0.0:
        for _ in range(n):
            z, z_mean, zdot_mean = bristle_step(z, w, h, sigma0, stribeck_g(w, fc, dfs, inv_vs))
            # sigma1*omega and alpha2*omega are in the exact linear part; the rest is held.
            f_bristle = sigma0 * z_mean + sigma1 * zdot_mean
            t_load = f_bristle - sigma1 * w + t_ext
            f_sum += f_bristle + alpha2 * w
            th, w, i = (
                th + p01 * w + p02 * i + cu0 + gt0 * t_load,
                p11 * w + p12 * i + cu1 + gt1 * t_load,
                p21 * w + p22 * i + cu2 + gt2 * t_load,
            )
            if i > i_max:
                i, isat = i_max, True
            elif i < -i_max:
                i, isat = -i_max, True
        f_mean = f_sum / n
    else:
        for _ in range(n):
            th, w, i = (
                th + p01 * w + p02 * i + cu0 + gt0 * t_ext,
                p11 * w + p12 * i + cu1 + gt1 * t_ext,
                p21 * w + p22 * i + cu2 + gt2 * t_ext,
            )
            if i > i_max:
                i, isat = i_max, True
            elif i < -i_max:
                i, isat = -i_max, True
        f_mean = 0.0
    return th, w, i, z, f_mean, u, vsat, isat


class DcDrive:
    """DC drive with optional LuGre friction, advanced one control period at a time."""

    def __init__(
        self,
        drive: DriveParams,
        friction: FrictionParams,
        dt_s: float,
        substeps: int | None = None,
    ) -> None:
        """Create the drive at rest.

        Args:
            drive: Electrical and mechanical parameters.
            friction: LuGre parameters; ``friction.enabled = False`` gives the no-load model.
            dt_s: Control period [s] over which one voltage is held.
            substeps: Sub-steps per period (default ``drive.substeps``).
        """
        check_period(dt_s)
        n = drive.substeps if substeps is None else int(substeps)
        if n < 1:
            msg = f"substeps = {n!r} is out of range: expected an integer >= 1"
            raise ValueError(msg)
        if not friction.enabled:
            n = 1  # the linear drive is exact in one step; sub-steps would only repeat it
        self.drive = drive
        self.friction = friction
        self.dt_s = dt_s
        self.substeps = n
        self.h = dt_s / n
        #: The constants of :func:`drive_step`.
        self.coefficients = drive_coefficients(drive, friction, dt_s, n)
        self.theta = 0.0
        self.omega = 0.0
        self.current = 0.0
        self.z = 0.0
        #: Mean friction torque F of eq. 2 over the last period [N*m].
        self.friction_torque = 0.0
        #: Voltage actually applied over the last period after the limit [V].
        self.applied_voltage = 0.0
        #: True if the voltage or current limit acted during the last period.
        self.voltage_saturated = False
        self.current_saturated = False

    def reset(self, theta: float = 0.0, omega: float = 0.0, current: float = 0.0, z: float = 0.0) -> None:
        """Set the state [rad, rad/s, A, rad]."""
        self.theta, self.omega, self.current, self.z = theta, omega, current, z
        self.friction_torque = 0.0
        self.applied_voltage = 0.0
        self.voltage_saturated = self.current_saturated = False

    def sample(self) -> DriveSample:
        """Return the measured state at the current instant."""
        return DriveSample(self.theta, self.omega, self.current)

    def step(self, voltage: float) -> None:
        """Advance one control period with ``voltage`` [V] held (clamped to the limit; NaN -> 0 V)."""
        (
            self.theta,
            self.omega,
            self.current,
            self.z,
            self.friction_torque,
            self.applied_voltage,
            self.voltage_saturated,
            self.current_saturated,
        ) = drive_step(self.coefficients, self.theta, self.omega, self.current, self.z, voltage)

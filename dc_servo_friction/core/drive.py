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
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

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


def discretize_linear(drive: DriveParams, damping: float, h: float) -> tuple[tuple[float, ...], ...]:
    """Exact ZOH discretization of the linear drive over h [s].

    State (theta, omega, i_A), inputs (u_A [V], T [N*m]), damping [N*m*s/rad] on omega.
    Returns the 3x5 matrix [Phi | Gamma] as nested tuples of floats.
    """
    a = np.zeros((5, 5))
    a[0, 1] = 1.0
    a[1, 1] = -damping / drive.J
    a[1, 2] = drive.K_phi / drive.J
    a[1, 4] = -1.0 / drive.J
    a[2, 1] = -drive.K_phi / drive.L_A
    a[2, 2] = -drive.R_A / drive.L_A
    a[2, 3] = 1.0 / drive.L_A
    m = expm(a * h)
    return tuple(tuple(float(x) for x in row) for row in m[:3, :])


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
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            msg = f"dt_s = {dt_s!r} is out of range: expected a finite period > 0 s"
            raise ValueError(msg)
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
        self._stribeck = stribeck_coefficients(friction) if friction.enabled else (0.0, 0.0, 0.0)
        damping = friction.alpha2 + friction.sigma1 if friction.enabled else 0.0
        r0, r1, r2 = discretize_linear(drive, damping, self.h)
        if not np.isfinite(np.concatenate([r0, r1, r2])).all():
            # e.g. R_A = 1e300: the matrix exponential overflows and every state would be NaN.
            msg = (
                f"drive: R_A = {drive.R_A:g} ohm, L_A = {drive.L_A:g} H, K_phi = {drive.K_phi:g} N*m/A, "
                f"J = {drive.J:g} kg*m^2 give a non-finite discretised plant at a step of {self.h:g} s: "
                "expected physical values"
            )
            raise ConfigError(msg)
        # theta does not feed back, so column 0 of Phi is (1, 0, 0) and is not stored.
        self._p01, self._p02, self._gu0, self._gt0 = r0[1], r0[2], r0[3], r0[4]
        self._p11, self._p12, self._gu1, self._gt1 = r1[1], r1[2], r1[3], r1[4]
        self._p21, self._p22, self._gu2, self._gt2 = r2[1], r2[2], r2[3], r2[4]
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
        d = self.drive
        limit = d.voltage_limit
        if not math.isfinite(voltage):
            voltage = 0.0  # never apply a non-finite voltage: safe state
        u = voltage
        self.voltage_saturated = False
        if u > limit:
            u, self.voltage_saturated = limit, True
        elif u < -limit:
            u, self.voltage_saturated = -limit, True
        self.applied_voltage = u
        i_max = d.current_limit
        t_ext = d.external_torque
        h = self.h
        th, w, i, z = self.theta, self.omega, self.current, self.z
        p01, p02, p11, p12, p21, p22 = self._p01, self._p02, self._p11, self._p12, self._p21, self._p22
        gt0, gt1, gt2 = self._gt0, self._gt1, self._gt2
        # The voltage is held over the period: its contribution to each sub-step is a constant.
        cu0, cu1, cu2 = self._gu0 * u, self._gu1 * u, self._gu2 * u
        f_sum = 0.0
        isat = False
        fp = self.friction
        if fp.enabled:
            sigma0, sigma1, alpha2 = fp.sigma0, fp.sigma1, fp.alpha2
            fc, dfs, inv_vs = self._stribeck
            for _ in range(self.substeps):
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
            self.friction_torque = f_sum / self.substeps
        else:
            for _ in range(self.substeps):
                th, w, i = (
                    th + p01 * w + p02 * i + cu0 + gt0 * t_ext,
                    p11 * w + p12 * i + cu1 + gt1 * t_ext,
                    p21 * w + p22 * i + cu2 + gt2 * t_ext,
                )
                if i > i_max:
                    i, isat = i_max, True
                elif i < -i_max:
                    i, isat = -i_max, True
            self.friction_torque = 0.0
        self.theta, self.omega, self.current, self.z = th, w, i, z
        self.current_saturated = isat

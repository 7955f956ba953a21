"""LuGre friction model, eqs. 1-3 of the paper (Canudas de Wit et al., 1995).

dz/dt = v - sigma0 |v| z / g(v)                        (1)
F     = sigma0 z + sigma1 dz/dt + alpha2 v             (2)
g(v)  = Fc + (Fs - Fc) exp(-(v / vs)^2)                (3)

The bristle equation is stiff (its rate sigma0 |v| / g(v) reaches 1e7 1/s at full speed), so it is
never integrated with forward Euler. With v frozen over a step h, eq. 1 is linear in z and has the
exact solution used by :func:`bristle_step`, which is stable and exact for any h. This module is
the only implementation of eqs. 1-3; the plant and the model-based baseline both call it. The
per-sample functions are kernels (:mod:`dc_servo_friction.core.kernel`): plain Python for the nodes,
compiled for the offline engine.
"""

from __future__ import annotations

import math

from dc_servo_friction.core.kernel import check_period, kernel
from dc_servo_friction.core.params import FrictionParams

_expm1 = math.expm1
_exp = math.exp

#: Below this a h, :func:`bristle_step` evaluates the mean deflection by its series (see there).
SERIES_BELOW = 1.0e-2


def stribeck_coefficients(p: FrictionParams) -> tuple[float, float, float]:
    """Return (Fc [N*m], Fs - Fc [N*m], 1 / vs [s/rad]): eq. 3's constants for :func:`stribeck_g`."""
    return p.Fc, p.Fs - p.Fc, 1.0 / p.vs


@kernel
def stribeck_g(v: float, fc: float, dfs: float, inv_vs: float) -> float:
    """Return g(v) [N*m] of eq. 3 from :func:`stribeck_coefficients` (the drive's sub-step loop)."""
    r = v * inv_vs
    return fc + dfs * _exp(-r * r)


def stribeck(v: float, p: FrictionParams) -> float:
    """Return g(v) [N*m] of eq. 3 for velocity v [rad/s]."""
    return stribeck_g(v, *stribeck_coefficients(p))


def steady_state_friction(v: float, p: FrictionParams) -> float:
    """Return the sliding friction g(v) sgn(v) + alpha2 v [N*m] that eqs. 1-2 reach at constant v."""
    if v == 0.0:
        return 0.0
    return math.copysign(stribeck(v, p), v) + p.alpha2 * v


@kernel
def bristle_step(z0: float, v: float, h: float, sigma0: float, g: float) -> tuple[float, float, float]:
    """Advance eq. 1 exactly over h [s] with velocity v [rad/s] and g = g(v) [N*m] held.

    With a = sigma0 |v| / g, eq. 1 reads dz/dt = v - a z, whose solution relaxes to
    z_ss = sgn(v) g / sigma0 with rate a. With x = a h:

        z_end  = z0 + (z_ss - z0) (1 - exp(-x))
        z_mean = z0 + (z_ss - z0) phi(x),   phi(x) = 1 - (1 - exp(-x)) / x = x/2 - x^2/6 + x^3/24 - x^4/120 + ...

    ``expm1`` keeps 1 - exp(-x) exact for small x. phi(x) in closed form cancels about
    log10(1/x) digits (a relative error of about 2e-16 / x), so below :data:`SERIES_BELOW` it
    takes the series to x^5, whose truncation error is x^5 / 2520 relative: at most about 4e-14
    either way. Both weights lie in
    [0, 1], so z_end and z_mean are convex combinations of z0 and z_ss for every x >= 0 (the
    sticking limit x -> 0 gives z -> z0 + v h).

    Returns:
        (z at the end [rad], mean z over the step [rad], mean dz/dt = (z_end - z0) / h [rad/s]).
        A plain tuple: this runs ten times per control period.
    """
    x = sigma0 * abs(v) / g * h
    z_ss = g / sigma0 if v > 0.0 else -g / sigma0
    gap = z_ss - z0
    dz = gap * -_expm1(-x)  # (z_ss - z0) (1 - exp(-x))
    if x < SERIES_BELOW:
        phi = x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0 - x * (1.0 / 120.0 - x * (1.0 / 720.0)))))
    else:
        phi = 1.0 + _expm1(-x) / x  # = (x + expm1(-x)) / x, and 1 (not inf/inf) when x overflows
    return z0 + dz, z0 + gap * phi, dz / h


@kernel
def lugre_force(z: float, zdot: float, v: float, sigma0: float, sigma1: float, alpha2: float) -> float:  # noqa: PLR0917
    """Return F [N*m] of eq. 2 from z [rad], dz/dt [rad/s], v [rad/s] and the coefficients of eq. 2."""
    return sigma0 * z + sigma1 * zdot + alpha2 * v


def friction_force(z: float, zdot: float, v: float, p: FrictionParams) -> float:
    """Return F [N*m] of eq. 2 from deflection z [rad], dz/dt [rad/s] and velocity v [rad/s]."""
    return lugre_force(z, zdot, v, p.sigma0, p.sigma1, p.alpha2)


def observer_coefficients(p: FrictionParams, dt_s: float) -> tuple[float, ...]:
    """Return (h [s], sigma0, sigma1, alpha2, Fc, Fs - Fc, 1 / vs): the constants of :func:`observer_update`."""
    return (dt_s, p.sigma0, p.sigma1, p.alpha2, *stribeck_coefficients(p))


@kernel
def observer_update(k: tuple[float, ...], z: float, v: float) -> tuple[float, float]:
    """Advance eqs. 1-3 one period h with v [rad/s] held from bristle state z [rad].

    Args:
        k: :func:`observer_coefficients`.
        z: Bristle deflection at the start of the period [rad].
        v: Velocity held over the period [rad/s].

    Returns:
        (z at the end of the period [rad], mean friction F over the period [N*m]).
    """
    h, sigma0, sigma1, alpha2, fc, dfs, inv_vs = k
    z, z_mean, zdot_mean = bristle_step(z, v, h, sigma0, stribeck_g(v, fc, dfs, inv_vs))
    return z, lugre_force(z_mean, zdot_mean, v, sigma0, sigma1, alpha2)


class LuGreObserver:
    """LuGre model driven by a velocity signal: predicts friction F [N*m] (used by the feedforward baseline)."""

    def __init__(self, params: FrictionParams, dt_s: float) -> None:
        """Create the observer for a fixed update period dt_s [s]."""
        check_period(dt_s)
        self.params = params
        self.dt_s = dt_s
        #: The constants of :func:`observer_update`.
        self.coefficients = observer_coefficients(params, dt_s)
        self.z = 0.0

    def reset(self) -> None:
        """Forget the bristle state."""
        self.z = 0.0

    def update(self, v: float) -> float:
        """Advance one period with velocity v [rad/s] held; return the mean friction over it [N*m]."""
        self.z, force = observer_update(self.coefficients, self.z, v)
        return force

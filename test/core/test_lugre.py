"""LuGre friction, eqs. 1-3: Stribeck steady state, presliding stiffness, exact bristle step, frictional lag.

Every expected number is a closed form of eqs. 1-3 evaluated in the test (or a quadrature of one), never a
value read back from the code under test.
"""

from __future__ import annotations

import decimal
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.lugre import (
    SERIES_BELOW,
    LuGreObserver,
    bristle_step,
    friction_force,
    steady_state_friction,
    stribeck,
)
from dc_servo_friction.core.params import DriveParams, FrictionParams

DEFAULT = FrictionParams()


def g_closed_form(v: float, p: FrictionParams) -> float:
    """Eq. 3 written out: g(v) = Fc + (Fs - Fc) exp(-(v/vs)^2) [N*m]."""
    return p.Fc + (p.Fs - p.Fc) * math.exp(-((v / p.vs) ** 2))


def g_prime(v: float, p: FrictionParams) -> float:
    """dg/dv of eq. 3 [N*m*s/rad]."""
    return -(p.Fs - p.Fc) * 2.0 * v / p.vs**2 * math.exp(-((v / p.vs) ** 2))


VELOCITIES = (-2.0, -0.3, -0.1, -0.02, 1.0e-3, 0.05, 0.1, 0.3, 2.0, 40.0)


@pytest.mark.parametrize("v", VELOCITIES)
def test_stribeck_curve_matches_g_of_v(v: float) -> None:
    assert_allclose(stribeck(v, DEFAULT), g_closed_form(v, DEFAULT), rtol=1e-15)
    expected = math.copysign(g_closed_form(v, DEFAULT), v) + DEFAULT.alpha2 * v
    assert_allclose(steady_state_friction(v, DEFAULT), expected, rtol=1e-15)


def test_stribeck_curve_limits_are_fs_at_rest_and_fc_in_full_sliding() -> None:
    assert stribeck(0.0, DEFAULT) == pytest.approx(DEFAULT.Fs, rel=1e-15)
    assert stribeck(100.0 * DEFAULT.vs, DEFAULT) == pytest.approx(DEFAULT.Fc, rel=1e-15)
    assert steady_state_friction(0.0, DEFAULT) == 0.0


@pytest.mark.parametrize("v", VELOCITIES)
@pytest.mark.parametrize("z0_fraction", [-1.0, 0.0, 0.5])
def test_stribeck_steady_state_matches_g_of_v(v: float, z0_fraction: float) -> None:
    """Eqs. 1-2 at constant v: z -> sgn(v) g(v)/sigma0, dz/dt -> 0, F -> g(v) sgn(v) + alpha2 v."""
    p = DEFAULT
    z = z0_fraction * p.Fs / p.sigma0
    h = 1.0e-3
    rate = p.sigma0 * abs(v) / g_closed_form(v, p)  # relaxation rate of eq. 1 [1/s]
    steps = math.ceil(40.0 / (rate * h)) + 1  # 40 time constants: exp(-40) ~ 4e-18
    for _ in range(steps):
        z, z_mean, zdot_mean = bristle_step(z, v, h, p.sigma0, stribeck(v, p))
    expected = math.copysign(g_closed_form(v, p), v) + p.alpha2 * v
    assert_allclose(z, math.copysign(g_closed_form(v, p), v) / p.sigma0, rtol=1e-12)
    assert abs(zdot_mean) < 1e-12 * abs(v)
    assert_allclose(friction_force(z_mean, zdot_mean, v, p), expected, rtol=1e-12)


@pytest.mark.parametrize("v", [-0.3, 0.02, 0.1, 2.0])
def test_lugre_observer_converges_to_sliding_friction(v: float) -> None:
    p = DEFAULT
    obs = LuGreObserver(p, 1.0e-3)
    for _ in range(5000):  # 5 s: >= 40 relaxation times for |v| >= 0.02 rad/s
        f = obs.update(v)
    assert_allclose(f, math.copysign(g_closed_form(v, p), v) + p.alpha2 * v, rtol=1e-12)
    obs.reset()
    assert obs.z == 0.0


@pytest.mark.parametrize("u_v", [0.8, 1.0, 3.0, -5.0, 20.0])
def test_drive_under_constant_voltage_slides_at_closed_form_speed_with_stribeck_friction(u_v: float) -> None:
    """DcDrive.friction_torque at constant velocity is the Stribeck steady state, and the speed is eq. 4's.

    A constant voltage above break-away drives the motor to a constant speed (the back-EMF damping
    K_phi^2/R_A dominates -dg/dv at these speeds, |omega| >> vs). There eq. 4 with dω/dt = 0 and
    exp(-(ω/vs)^2) = 0 gives ω = (u - sgn(u) R_A Fc / K_phi) / (K_phi + R_A alpha2 / K_phi).
    """
    d, p = DriveParams(), DEFAULT
    drive = DcDrive(d, p, 1.0e-3)
    for _ in range(3000):  # 3 s >> Tm = 40 ms
        drive.step(u_v)
    w_expected = (u_v - math.copysign(d.R_A * p.Fc / d.K_phi, u_v)) / (d.K_phi + d.R_A * p.alpha2 / d.K_phi)
    assert_allclose(drive.omega, w_expected, rtol=1e-9)
    f_expected = math.copysign(g_closed_form(drive.omega, p), drive.omega) + p.alpha2 * drive.omega
    assert_allclose(drive.friction_torque, f_expected, rtol=1e-9)
    assert_allclose(d.K_phi * drive.current, f_expected, rtol=1e-9)  # torque balance J dω/dt = 0


@pytest.mark.parametrize("x", [1.0e-9, 1.0e-8, 1.0e-7, -3.0e-7])
def test_presliding_friction_is_sigma0_times_displacement(x: float) -> None:
    """Presliding: for |x| << Fs/sigma0 (3e-5 rad) the bristle acts as a spring, F ≈ sigma0 x.

    Quasi-static motion (x covered in 1000 s, v << vs so g = Fs) from z = 0: eq. 1 in terms of the
    displacement x gives z(x) = (Fs/sigma0)(1 - exp(-sigma0 |x| / Fs)) sgn(x), so
    F/(sigma0 x) = 1 - sigma0 |x| / (2 Fs) + O(x^2); the damping terms sigma1 dz/dt + alpha2 v are O(v)
    and add (sigma1 + alpha2) |v| / (sigma0 |x|) ~ 5e-7 at most.
    """
    p = DEFAULT
    v = x * 1.0e-3
    n = 1000
    h = abs(x) / abs(v) / n
    z = 0.0
    for _ in range(n):
        z, _, _ = bristle_step(z, v, h, p.sigma0, stribeck(v, p))
    g = g_closed_form(v, p)
    z_expected = math.copysign(g / p.sigma0 * -math.expm1(-p.sigma0 * abs(x) / g), x)
    assert_allclose(z, z_expected, rtol=1e-9)
    force = friction_force(z, v - p.sigma0 * abs(v) * z / g, v, p)
    bound = p.sigma0 * abs(x) / (2.0 * p.Fs) + (p.sigma1 + p.alpha2) * abs(v) / (p.sigma0 * abs(x))
    assert_allclose(force, p.sigma0 * x, rtol=1.01 * bound)


@pytest.mark.parametrize("u_v", [0.002, 0.02, -0.01])
def test_drive_below_breakaway_rests_on_the_bristle_spring(u_v: float) -> None:
    """A constant voltage below break-away (K_phi u/R_A < Fs) is held by the bristles.

    At rest ω = 0, i = u/R_A and J dω/dt = 0 gives F = sigma0 z = K_phi u / R_A exactly. The shaft
    position is the presliding displacement of the monotone loading curve,
    θ = -(Fs/sigma0) ln(1 - sigma0 |z| / Fs) sgn(z) ≈ z (1 + sigma0 |z| / (2 Fs)): the drive's
    presliding stiffness is sigma0. 1000 sub-steps make the splitting error of the drive negligible.
    """
    d, p = DriveParams(), DEFAULT
    drive = DcDrive(d, p, 1.0e-3, substeps=1000)
    for _ in range(80):  # presliding resonance 2236 rad/s (damping ratio 0.5) and T_A = 2 ms: settled to 1e-13
        drive.step(u_v)
    f_expected = d.K_phi * u_v / d.R_A
    assert_allclose(drive.friction_torque, f_expected, rtol=1e-9)
    assert_allclose(p.sigma0 * drive.z, f_expected, rtol=1e-9)
    assert abs(drive.omega) < 1e-9
    z = f_expected / p.sigma0
    theta_expected = math.copysign(-p.Fs / p.sigma0 * math.log1p(-p.sigma0 * abs(z) / p.Fs), z)
    assert_allclose(drive.theta, theta_expected, rtol=2e-5)


@pytest.mark.parametrize("v", [-0.5, 1.0e-3, 0.1, 3.0])
@pytest.mark.parametrize("h", [1.0e-6, 1.0e-4, 1.0e-2])
def test_bristle_step_is_the_exact_solution_of_eq1(v: float, h: float) -> None:
    """With v frozen, eq. 1 is dz/dt = v - a z, a = sigma0|v|/g: z(t) = z_ss + (z0 - z_ss) e^{-a t}."""
    p = DEFAULT
    g = g_closed_form(v, p)
    a = p.sigma0 * abs(v) / g
    z_ss = math.copysign(g / p.sigma0, v)
    z0 = -0.7 * p.Fs / p.sigma0
    z1, z_mean, zdot_mean = bristle_step(z0, v, h, p.sigma0, g)
    assert_allclose(z1, z_ss + (z0 - z_ss) * math.exp(-a * h), rtol=1e-12, atol=1e-22)
    mean_expected = z_ss + (z0 - z_ss) * -math.expm1(-a * h) / (a * h)  # (1/h) ∫ z dt
    assert_allclose(z_mean, mean_expected, rtol=1e-12, atol=1e-22)
    assert_allclose(zdot_mean, (z1 - z0) / h, rtol=1e-12)


@pytest.mark.parametrize("v", [-0.5, 0.1, 3.0])
def test_bristle_step_composes_like_the_exact_flow(v: float) -> None:
    """An exact flow is a semigroup: one step of 2h equals two steps of h (forward Euler would not)."""
    p = DEFAULT
    g = g_closed_form(v, p)
    z0 = 0.3 * p.Fs / p.sigma0
    for h in (1.0e-5, 1.0e-3, 1.0):  # a h from ~0.03 to ~1e5: stable at any step
        one = bristle_step(z0, v, 2.0 * h, p.sigma0, g)[0]
        half = bristle_step(z0, v, h, p.sigma0, g)[0]
        two = bristle_step(half, v, h, p.sigma0, g)[0]
        assert_allclose(one, two, rtol=1e-12, atol=1e-20)
        assert abs(one) <= p.Fs / p.sigma0


def _phi_exact(x: float) -> float:
    """phi(x) = 1 - (1 - exp(-x)) / x in 60-digit decimal arithmetic (the reference of the mean deflection)."""
    with decimal.localcontext() as ctx:
        ctx.prec = 60
        xd = decimal.Decimal(x)
        return float(1 - (1 - (-xd).exp()) / xd)


@pytest.mark.parametrize("a_h", [1.0e-14, 1.0e-9, 1.0e-7, 1.0e-5, 1.0e-3, 9.0e-3, 1.0e-2, 1.1e-2, 1.0e-1, 3.0, 50.0])
def test_bristle_mean_deflection_keeps_full_precision_at_every_a_h(a_h: float) -> None:
    """z_mean = z0 + (z_ss - z0) phi(a h) to 1e-13 relative for a h from 1e-14 to 50 (series below 1e-2).

    The closed form z_ss - dz / (a h) lost about log10(1 / (a h)) digits: 7 digits at a h = 1e-7.
    """
    p = DEFAULT
    v = 1.0e-6
    g = p.Fs
    h = a_h * g / (p.sigma0 * abs(v))
    z_ss = g / p.sigma0
    # From z0 = 0, z_mean = z_ss phi(a h) carries phi's relative precision undiluted.
    _, z_mean, _ = bristle_step(0.0, v, h, p.sigma0, g)
    assert_allclose(z_mean / z_ss, _phi_exact(a_h), rtol=1.0e-13)


def test_bristle_series_and_closed_form_agree_at_the_switch() -> None:
    """Either side of SERIES_BELOW the two forms give the same mean deflection to 1e-13 (no step in the map)."""
    p = DEFAULT
    g, v = p.Fs, 1.0e-3
    h0 = SERIES_BELOW * g / (p.sigma0 * v)
    below = bristle_step(0.0, v, h0 * (1.0 - 1.0e-12), p.sigma0, g)[1]
    above = bristle_step(0.0, v, h0, p.sigma0, g)[1]
    assert_allclose(below, above, rtol=1.0e-11)


def test_bristle_step_at_zero_velocity_holds_the_deflection() -> None:
    z1, z_mean, zdot_mean = bristle_step(1.0e-5, 0.0, 1.0e-3, DEFAULT.sigma0, DEFAULT.Fs)
    assert (z1, z_mean, zdot_mean) == (1.0e-5, 1.0e-5, 0.0)


@pytest.mark.parametrize("dt_s", [0.0, -1.0e-3, math.nan, math.inf])
def test_lugre_observer_rejects_a_bad_period(dt_s: float) -> None:
    with pytest.raises(ValueError, match="dt_s"):
        LuGreObserver(DEFAULT, dt_s)


# --- frictional lag: the hysteresis of friction versus velocity under sinusoidal velocity ----------------


def lag_loop(
    p: FrictionParams, freq_hz: float, v0: float, va: float, n_per: int = 4000
) -> tuple[float, np.ndarray, np.ndarray]:
    """Drive eqs. 1-2 with v(t) = v0 + va sin(2 pi f t) (v > 0: no reversal) for 3 periods.

    Returns the loop integral ∮ F dv over the last period [N*m*rad/s] and the samples (v, F) of it.
    ∮ F dv = ∫ (F_increasing - F_decreasing) dv: positive if the friction is higher while the velocity
    increases (the loop is run clockwise in the (v, F) plane).
    """
    w = 2.0 * math.pi * freq_hz
    h = 1.0 / freq_hz / n_per
    z = math.copysign(g_closed_form(v0, p), v0) / p.sigma0
    vs_, fs_ = [], []
    for k in range(3 * n_per):
        v = v0 + va * math.sin(w * (k + 0.5) * h)
        z, z_mean, zdot_mean = bristle_step(z, v, h, p.sigma0, stribeck(v, p))
        if k >= 2 * n_per:
            vs_.append(v)
            fs_.append(friction_force(z_mean, zdot_mean, v, p))
    v_arr, f_arr = np.asarray(vs_), np.asarray(fs_)
    dv = np.diff(np.append(v_arr, v_arr[0]))
    f_mid = 0.5 * (f_arr + np.roll(f_arr, -1))
    return float(np.sum(f_mid * dv)), v_arr, f_arr


def lag_loop_first_order(p: FrictionParams, freq_hz: float, v0: float, va: float) -> float:
    """Slow-variation limit of ∮ F dv, from eqs. 1-2 to first order in the lag.

    With z = z_ss(v) + δ, z_ss = g(v)/sigma0 (v > 0) and dz/dt ≈ g'(v) v'/sigma0, eq. 1 gives
    δ = -(dz/dt)/a with a = sigma0 v / g, so F - F_ss = (dz/dt)(sigma1 - g(v)/v) and
    ∮ F dv = ∫_0^T (g'(v)/sigma0)(sigma1 - g(v)/v) v'(t)^2 dt  (∝ frequency).
    """
    from scipy.integrate import quad

    w = 2.0 * math.pi * freq_hz

    def integrand(t: float) -> float:
        v = v0 + va * math.sin(w * t)
        vdot = va * w * math.cos(w * t)
        return g_prime(v, p) / p.sigma0 * (p.sigma1 - g_closed_form(v, p) / v) * vdot * vdot

    return float(quad(integrand, 0.0, 1.0 / freq_hz, limit=200)[0])


@pytest.mark.parametrize(("v0", "va"), [(0.03, 0.02), (0.1, 0.09)])
@pytest.mark.parametrize("freq_hz", [0.1, 1.0])
def test_frictional_lag_loop_area_matches_first_order_lag_formula(v0: float, va: float, freq_hz: float) -> None:
    area, _, _ = lag_loop(DEFAULT, freq_hz, v0, va)
    assert_allclose(area, lag_loop_first_order(DEFAULT, freq_hz, v0, va), rtol=2e-3)


def test_friction_is_higher_for_increasing_than_for_decreasing_velocity() -> None:
    """Frictional lag with the orientation of Canudas de Wit et al. (1995), Fig. 5, and Olsson et al. (1998).

    Unidirectional sinusoidal velocity in the Stribeck regime: the friction is higher while the velocity
    increases than while it decreases, ∮ F dv > 0 (clockwise loop in the (v, F) plane), and the loop widens
    with the rate of the velocity change. By the first-order formula this orientation holds where
    sigma1 < g(v)/|v| (the published parameters satisfy it; here v in [0.01, 0.05] rad/s gives
    g/v >= 0.59 > sigma1 = 0.447 N*m*s/rad).
    """
    p = DEFAULT
    areas = []
    for freq_hz in (1.0, 10.0, 50.0):
        area, v, f = lag_loop(p, freq_hz, 0.03, 0.02)
        areas.append(area)
        # Branch by branch at equal velocity: rising half-period vs falling half-period.
        n = v.size
        rising = slice(0, n // 4), slice(3 * n // 4, n)
        v_up = np.concatenate([v[rising[1]], v[rising[0]]])
        f_up = np.concatenate([f[rising[1]], f[rising[0]]])
        v_dn, f_dn = v[n // 4 : 3 * n // 4][::-1], f[n // 4 : 3 * n // 4][::-1]
        grid = np.linspace(0.015, 0.045, 31)
        gap = np.interp(grid, v_up, f_up) - np.interp(grid, v_dn, f_dn)
        assert np.all(gap > 0.0), f"f = {freq_hz} Hz: min F_up - F_down = {gap.min():.3e} N*m"
    assert areas[0] > 0.0
    assert areas[0] < areas[1] < areas[2]


def test_frictional_lag_reverses_when_sigma1_exceeds_g_over_v() -> None:
    """The lag loop turns the other way where sigma1 > g(v)/|v|.

    Around v = vs the default plant has sigma1 = 0.447 > g(v)/v ≈ 0.25 N*m*s/rad: the bristle damping
    outweighs the lagging spring and the loop runs the other way (∮ F dv < 0); with sigma1 = 0 it is the
    classical orientation again. The first-order formula predicts both signs.
    """
    p = DEFAULT
    area, _, _ = lag_loop(p, 1.0, 0.1, 0.09)
    assert area < 0.0
    assert lag_loop_first_order(p, 1.0, 0.1, 0.09) < 0.0
    undamped = FrictionParams(sigma1=0.0)
    area0, _, _ = lag_loop(undamped, 1.0, 0.1, 0.09)
    assert area0 > 0.0
    assert_allclose(area0, lag_loop_first_order(undamped, 1.0, 0.1, 0.09), rtol=2e-3)


def test_frictional_lag_vanishes_in_the_quasi_static_limit() -> None:
    """The loop area is first order in the frequency: a 10x slower variation gives a 10x smaller loop."""
    a1, _, _ = lag_loop(DEFAULT, 1.0, 0.03, 0.02)
    a01, _, _ = lag_loop(DEFAULT, 0.1, 0.03, 0.02)
    assert_allclose(a1 / a01, 10.0, rtol=5e-3)


def test_bristle_step_stays_finite_when_a_h_overflows() -> None:
    # sigma0 |v| h / g overflows to inf: the mean deflection is z_ss (phi = 1), not inf / inf = NaN.
    z_end, z_mean, zdot = bristle_step(0.0, 1.0e300, 1.0e-4, 1.0e10, 1.0e-3)
    assert (z_end, z_mean) == (1.0e-13, 1.0e-13)
    assert zdot == pytest.approx(1.0e-9)

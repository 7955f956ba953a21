"""Controller transfer functions (eqs. 6-8), margins of the discrete no-load loop and gain scheduling (eq. 11).

The discrete loop is rebuilt here from the paper's symbols with scipy only (Tustin controller, ZOH plant
with its integrator, one sample of computation delay), and its frequency response comes from
scipy.signal.dfreqresp with the crossovers refined by brentq: an independent path to every margin.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import optimize, signal

from dc_servo_friction.core.noload import NoLoadLoop
from dc_servo_friction.core.params import Config, ControlParams, DriveParams
from dc_servo_friction.core.schedule import (
    controller_tf,
    margins,
    max_gain,
    motor_tf,
    requested_gain,
    schedule_gain,
    without_gain_choice,
)
from dc_servo_friction.core.schema import ConfigError

DRIVES = {
    "default": DriveParams(),
    "slow_inductive": DriveParams(R_A=0.5, L_A=2.0e-2, K_phi=0.05, J=1.0e-3),
    "fast_resistive": DriveParams(R_A=8.0, L_A=1.0e-4, K_phi=0.3, J=5.0e-5),
}
CONTROLS = {
    "default": ControlParams(),
    "wc5_tf2ms": ControlParams(wc_ratio=5.0, T_F=2.0e-3),
    "wc1.5_2kHz": ControlParams(wc_ratio=1.5, T_F=5.0e-4, rate_hz=2000.0),
}


def paper_symbols(d: DriveParams) -> tuple[float, float, float, float]:
    """T_m, T_A, ω_N and ξ of eqs. 5 and 8 from the drive's parameters."""
    tm = d.J * d.R_A / d.K_phi**2
    ta = d.L_A / d.R_A
    wn = 1.0 / math.sqrt(tm * ta)
    xi = tm * wn / 2.0  # T_m T_A s^2 + T_m s + 1 = (s^2 + 2 ξ ω_N s + ω_N^2) / ω_N^2
    return tm, ta, wn, xi


def independent_loop(d: DriveParams, c: ControlParams) -> tuple[np.ndarray, np.ndarray, float]:
    """(num, den, dt) in z of C(z) P(z) z^-1: Tustin(H_R H_inv normalised), ZOH(H_Mcc/s), one-sample delay."""
    tm, ta, wn, xi = paper_symbols(d)
    wc = c.wc_ratio * wn
    dt = 1.0 / c.rate_hz
    c_num = (wc / wn) ** 2 * np.array([1.0, 2.0 * xi * wn, wn * wn])
    c_den = np.polymul([c.T_F, 1.0], [1.0, 2.0 * xi * wc, wc * wc])
    cb, ca, _ = signal.cont2discrete((c_num, c_den), dt, method="bilinear")
    pb, pa, _ = signal.cont2discrete(([1.0], [d.K_phi * tm * ta, d.K_phi * tm, d.K_phi, 0.0]), dt, method="zoh")
    num = np.trim_zeros(np.polymul(np.squeeze(cb), np.squeeze(pb)), "f")
    den = np.polymul(np.polymul(np.squeeze(ca), np.squeeze(pa)), [1.0, 0.0])
    return num, den, dt


def scipy_margins(kp: float, d: DriveParams, c: ControlParams) -> tuple[float, float, float, float]:
    """(GM [dB], PM [deg], gain crossover [rad/s], closed-loop pole radius) from scipy.signal.dfreqresp."""
    num, den, dt = independent_loop(d, c)
    sys = signal.TransferFunction(kp * num, den, dt=dt)

    def resp(w: float) -> complex:
        return complex(signal.dfreqresp(sys, w=[w * dt])[1][0])

    w = np.linspace(1.0e-3, math.pi / dt * (1.0 - 1.0e-9), 100001)
    _, h = signal.dfreqresp(sys, w=w * dt)
    mag, phase = np.abs(h), np.unwrap(np.angle(h))
    i = int(np.nonzero(np.diff(np.sign(mag - 1.0)))[0][0])
    w_gc = optimize.brentq(lambda x: abs(resp(x)) - 1.0, w[i], w[i + 1], xtol=1e-12)
    pm = 180.0 + math.degrees(phase[i] + (np.angle(resp(w_gc)) - np.angle(h[i])))
    gm = math.inf
    j = np.nonzero(np.diff(np.sign(phase + math.pi)))[0]
    if j.size:
        w_pc = optimize.brentq(lambda x: resp(x).imag, w[j[0]], w[j[0] + 1], xtol=1e-12)
        gm = -20.0 * math.log10(abs(resp(w_pc)))
    radius = float(np.max(np.abs(np.roots(np.polyadd(den, kp * num)))))
    return gm, pm, w_gc, radius


# --- eqs. 5-8: the inverse replaces the motor poles by the ω_c poles --------------------------------------


@pytest.mark.parametrize("dname", sorted(DRIVES))
@pytest.mark.parametrize("cname", sorted(CONTROLS))
def test_inverse_times_motor_has_exactly_the_wc_poles(dname: str, cname: str) -> None:
    d, c = DRIVES[dname], CONTROLS[cname]
    _, _, wn, xi = paper_symbols(d)
    wc = c.wc_ratio * wn
    cn, cd = controller_tf(d, c)
    mn, md = motor_tf(d)
    # The zeros of H_inv are the motor poles (roots of T_m T_A s^2 + T_m s + 1).
    motor_poles = np.sort_complex(np.roots(md))
    assert_allclose(np.sort_complex(np.roots(cn)), motor_poles, rtol=1e-9)
    assert_allclose(np.sort_complex(motor_poles), np.sort_complex(np.roots([1.0, 2.0 * xi * wn, wn * wn])), rtol=1e-9)
    # After cancelling them, the poles are -1/T_F and the roots of s^2 + 2 ξ ω_c s + ω_c^2.
    num = np.polymul(cn, mn)
    den = np.polymul(cd, md)
    quotient, remainder = np.polydiv(den, num / num[0])
    assert_allclose(remainder, 0.0, atol=1e-9 * np.max(np.abs(den)))
    expected_poles = np.sort_complex(np.append(np.roots([1.0, 2.0 * xi * wc, wc * wc]), -1.0 / c.T_F))
    assert_allclose(np.sort_complex(np.roots(quotient)), expected_poles, rtol=1e-9)
    # H_R H_inv H_Mcc = ω_c^2 / (K_phi (T_F s + 1)(s^2 + 2 ξ ω_c s + ω_c^2)) at every frequency.
    s = 1j * np.logspace(-1, 5, 61)
    product = np.polyval(cn, s) * np.polyval(mn, s) / (np.polyval(cd, s) * np.polyval(md, s))
    closed_form = wc**2 / (d.K_phi * (c.T_F * s + 1.0) * (s * s + 2.0 * xi * wc * s + wc * wc))
    assert_allclose(product, closed_form, rtol=1e-9)


@pytest.mark.parametrize("dname", sorted(DRIVES))
@pytest.mark.parametrize("cname", sorted(CONTROLS))
def test_filter_times_inverse_has_unity_dc_gain(dname: str, cname: str) -> None:
    """Eq. 7 as printed has DC gain (ω_N/ω_c)^2; the core normalises H_R H_inv to 1 so Kp is in V/rad."""
    cn, cd = controller_tf(DRIVES[dname], CONTROLS[cname])
    assert_allclose(np.polyval(cn, 0.0) / np.polyval(cd, 0.0), 1.0, rtol=1e-12)


def test_motor_tf_is_eq5_with_the_default_time_constants() -> None:
    """Defaults: T_m = J R_A / K_phi^2 = 40 ms, T_A = L_A / R_A = 2 ms, ω_N = 1/sqrt(T_m T_A) = 111.8 rad/s."""
    d = DriveParams()
    assert_allclose([d.Tm, d.Ta, d.wN], [0.04, 0.002, 1.0 / math.sqrt(8.0e-5)], rtol=1e-12)
    assert_allclose(d.xi, 0.5 * math.sqrt(0.04 / 0.002), rtol=1e-12)
    num, den = motor_tf(d)
    assert_allclose(np.polyval(num, 0.0) / np.polyval(den, 0.0), 1.0 / d.K_phi, rtol=1e-12)
    assert_allclose(den, [d.K_phi * 0.04 * 0.002, d.K_phi * 0.04, d.K_phi], rtol=1e-12)


# --- margins against scipy's discrete frequency response ------------------------------------------------


@pytest.mark.parametrize("kp", [1.0, 5.0, 10.0, 20.0, 40.0])
@pytest.mark.parametrize("dname", sorted(DRIVES))
def test_margins_agree_with_scipy_dfreqresp(kp: float, dname: str) -> None:
    d, c = DRIVES[dname], ControlParams()
    m = margins(kp, d, c)
    gm, pm, w_gc, radius = scipy_margins(kp, d, c)
    assert m.kp == kp
    assert m.gain_margin_db == pytest.approx(gm, abs=1e-3)
    assert m.phase_margin_deg == pytest.approx(pm, abs=1e-3)
    assert m.crossover_rad_s == pytest.approx(w_gc, rel=1e-4)
    assert m.max_pole_radius == pytest.approx(radius, rel=1e-9)
    assert m.stable == (radius < 1.0)


@pytest.mark.parametrize("cname", sorted(CONTROLS))
def test_gain_margin_is_the_distance_to_the_stability_boundary(cname: str) -> None:
    """At Kp·10^(GM/20) the loop is marginal: a closed-loop pole on the unit circle."""
    d, c = DriveParams(), CONTROLS[cname]
    m = margins(1.0, d, c)
    k_crit = 10.0 ** (m.gain_margin_db / 20.0)
    assert margins(k_crit, d, c).max_pole_radius == pytest.approx(1.0, abs=1e-6)
    assert margins(0.99 * k_crit, d, c).stable
    assert not margins(1.01 * k_crit, d, c).stable
    assert margins(k_crit, d, c).gain_margin_db == pytest.approx(0.0, abs=1e-3)


def closed_loop_step(kp: float, config: Config, n: int, amplitude: float = 1.0e-3) -> np.ndarray:
    """θ_0 of the core's no-load loop (drive + controller, mode none) for a reference step."""
    loop = NoLoadLoop(config, kp)
    return np.array([loop.step(amplitude).state.theta for _ in range(n)])


# wc_ratio 3: a loop whose slowest pole decays over the whole window, so the envelope's rate is measurable
# before rounding (a faster omega_c, such as the default, reaches the rounding floor within it).
UNLIMITED = Config.from_values({"drive.voltage_limit": 1.0e9, "drive.current_limit": 1.0e9, "control.wc_ratio": 3.0})


@pytest.mark.parametrize("factor", [0.3, 0.6, 0.9, 1.1, 1.5])
def test_no_load_loop_as_run_equals_the_loop_the_margins_analyse(factor: float) -> None:
    """The no-load loop as it runs is the discrete loop the margins analyse.

    The core's NoLoadLoop step response equals Kp C P z^-1 / (1 + Kp C P z^-1) built independently,
    and its error envelope decays (Kp below the critical gain, reported stable) or grows (above it,
    reported unstable) at the rate of the largest closed-loop pole radius the margins report.
    """
    cfg = UNLIMITED
    d, c = cfg.nominal_drive, cfg.control
    k_crit = 10.0 ** (margins(1.0, d, c).gain_margin_db / 20.0)
    kp = factor * k_crit
    num, den, dt = independent_loop(d, c)
    n = 1500
    r = 1.0e-3
    _, y = signal.dlsim((kp * num, np.polyadd(den, kp * num), dt), np.full(n, r))
    theta = closed_loop_step(kp, cfg, n, r)
    # Compare where rounding has not yet been amplified by an unstable loop (1000 samples).
    assert_allclose(theta[:1000], y[:1000, 0], rtol=1e-8, atol=1e-9 * float(np.max(np.abs(y[:1000]))))
    m = margins(kp, d, c)
    assert m.stable == (factor < 1.0)
    err = np.abs(theta - r)
    rate = math.log(err[-250:].max() / err[-750:-500].max()) / 500.0
    assert_allclose(rate, math.log(m.max_pole_radius), rtol=0.05)
    if factor < 1.0:
        assert err[-250:].max() < 0.1 * r  # type-1 loop: the step error goes to zero
    else:
        assert err[-250:].max() > 10.0 * r


# --- max_gain and the schedule of eq. 11 ----------------------------------------------------------------


@pytest.mark.parametrize("cname", sorted(CONTROLS))
def test_max_gain_is_the_largest_gain_meeting_both_margins(cname: str) -> None:
    d, c = DriveParams(), CONTROLS[cname]
    k = max_gain(d, c)
    at = margins(k, d, c)
    above = margins(k * 1.001, d, c)
    assert at.stable
    assert at.gain_margin_db >= c.min_gain_margin_db
    assert at.phase_margin_deg >= c.min_phase_margin_deg
    binding = min(at.gain_margin_db - c.min_gain_margin_db, at.phase_margin_deg - c.min_phase_margin_deg)
    assert binding == pytest.approx(0.0, abs=1e-6)  # one of the two is exactly at its limit
    assert above.gain_margin_db < c.min_gain_margin_db or above.phase_margin_deg < c.min_phase_margin_deg


def test_max_gain_at_1_khz_with_a_1_ms_filter_is_set_by_the_30_degree_phase_margin() -> None:
    """ωc = 3 ωN, T_F = 1 ms, 1 kHz, GM >= 6 dB, PM >= 30 deg on the reference plant."""
    d = DriveParams()
    c = ControlParams(rate_hz=1000.0, T_F=1.0e-3, wc_ratio=3.0, min_gain_margin_db=6.0, min_phase_margin_deg=30.0)
    k = max_gain(d, c)
    _, pm, _, _ = scipy_margins(k, d, c)
    assert pm == pytest.approx(30.0, abs=1e-3)
    assert 8.0 < k < 16.0  # stable Kp is only about 8-16 V/rad at ωc = 3 ωN, T_F = 1 ms


def test_max_gain_follows_the_required_margins() -> None:
    d = DriveParams()
    strict = max_gain(d, ControlParams(min_phase_margin_deg=60.0))
    loose = max_gain(d, ControlParams(min_phase_margin_deg=10.0, min_gain_margin_db=1.0))
    default = max_gain(d, ControlParams())
    assert strict < default < loose
    assert margins(strict, d, ControlParams()).phase_margin_deg == pytest.approx(60.0, abs=1e-3)


@pytest.mark.parametrize("x_d", [1.0e-4, 1.0e-3, 1.0e-2, 0.5, 1.0])
@pytest.mark.parametrize("kp_xd", [0.1, 1.0])
def test_paper_schedule_is_kp_times_xd_constant(x_d: float, kp_xd: float) -> None:
    """Eq. 11: Kp x_d = Kp_xd, i.e. Kp = Kp_xd / x_d [V/rad]."""
    c = ControlParams(Kp_schedule="paper", Kp_xd=kp_xd)
    assert requested_gain(c, x_d) == pytest.approx(kp_xd / x_d, rel=1e-15)


@pytest.mark.parametrize(
    ("x_d", "expected"),
    [
        (1.0e-4, 16.0),
        (1.0e-2, 4.0),  # halfway in log x_d: sqrt(16 * 1) = 4
        (1.0e-3, 16.0**0.75),  # a quarter of the way: 16^(3/4) = 8
        (1.0, 1.0),
        (1.0e-6, 16.0),  # outside the table: the end values (no extrapolation)
        (10.0, 1.0),
    ],
)
def test_table_schedule_interpolates_in_log_log(x_d: float, expected: float) -> None:
    c = ControlParams(Kp_schedule="table", Kp_table_xd=(1.0e-4, 1.0), Kp_table_gain=(16.0, 1.0))
    assert requested_gain(c, x_d) == pytest.approx(expected, rel=1e-12)


def test_table_schedule_with_three_points_is_piecewise_power_law() -> None:
    c = ControlParams(Kp_schedule="table", Kp_table_xd=(1.0e-3, 1.0e-2, 1.0), Kp_table_gain=(20.0, 10.0, 1.0))
    # Between 1e-2 and 1: Kp = 10 * (x_d / 1e-2)^(log(1/10) / log(100)) = 10 (x_d/1e-2)^-0.5.
    for x_d in (1.0e-2, 3.0e-2, 0.1, 0.7):
        assert requested_gain(c, x_d) == pytest.approx(10.0 * (x_d / 1.0e-2) ** -0.5, rel=1e-12)
    assert requested_gain(c, math.sqrt(1.0e-5)) == pytest.approx(math.sqrt(200.0), rel=1e-12)


def test_fixed_schedule_ignores_the_scale() -> None:
    c = ControlParams(Kp_schedule="fixed", Kp=7.5)
    assert [requested_gain(c, x) for x in (1.0e-4, 1.0)] == [7.5, 7.5]


@pytest.mark.parametrize("x_d", [0.0, -1.0e-3, math.nan, math.inf])
def test_requested_gain_rejects_a_bad_scale(x_d: float) -> None:
    with pytest.raises(ConfigError, match=r"x_d = .* out of range"):
        requested_gain(ControlParams(), x_d)


CONTROL_1KHZ = ControlParams(
    rate_hz=1000.0,
    T_F=1.0e-3,
    wc_ratio=3.0,
    Kp_schedule="paper",
    Kp_xd=0.1,
    min_gain_margin_db=6.0,
    min_phase_margin_deg=30.0,
)


def test_schedule_keeps_a_gain_inside_the_margins() -> None:
    d, c = DriveParams(), CONTROL_1KHZ  # paper law: Kp = 0.1 V / 1e-2 rad = 10 V/rad < limit (11.4)
    decision = schedule_gain(d, c, 1.0e-2)
    assert decision.kp == pytest.approx(10.0, rel=1e-15)
    assert decision.requested == decision.kp
    assert not decision.clamped
    assert decision.margins.kp == decision.kp
    assert decision.limit == pytest.approx(max_gain(d, c), rel=1e-12)
    assert "clamped" not in decision.describe()


def test_clamp_policy_clamps_to_the_margin_limit_and_says_so() -> None:
    d, c = DriveParams(), replace(CONTROL_1KHZ, stability_policy="clamp")
    decision = schedule_gain(d, c, 1.0e-3)  # paper law asks 0.1 V / 1e-3 rad = 100 V/rad
    limit = max_gain(d, c)
    assert decision.requested == pytest.approx(100.0, rel=1e-12)
    assert decision.clamped
    assert decision.kp == pytest.approx(limit, rel=1e-12)
    assert decision.margins.phase_margin_deg >= c.min_phase_margin_deg - 1e-9
    text = decision.describe()
    assert "clamped" in text
    assert "100" in text
    assert f"{limit:.4g}" in text


def test_refuse_policy_refuses_with_the_reason() -> None:
    d, c = DriveParams(), replace(CONTROL_1KHZ, stability_policy="refuse")
    with pytest.raises(ConfigError) as info:
        schedule_gain(d, c, 1.0e-3)
    msg = str(info.value)
    limit = max_gain(d, c)
    for part in ("Kp = 100", "x_d = 0.001", "violates the margins", f"{limit:.4g}", "refuse", "30 deg", "6 dB"):
        assert part in msg, (part, msg)
    # A gain inside the margins is accepted by the same policy.
    assert not schedule_gain(d, c, 1.0e-2).clamped


def test_schedule_of_the_no_load_model_uses_the_nominal_drive() -> None:
    """Model error: the controller's view (nominal factors) sets the limit, not the true drive."""
    cfg = Config.from_values({"nominal.J_factor": 2.0})
    limit_true = max_gain(cfg.drive, cfg.control)
    limit_nominal = max_gain(cfg.nominal_drive, cfg.control)
    assert limit_nominal != pytest.approx(limit_true, rel=1e-3)
    assert replace(cfg.drive, J=2.0 * cfg.drive.J) == cfg.nominal_drive


def true_gain_margin_db(kp: float, d: DriveParams, c: ControlParams) -> float:
    """Distance to instability by bisection on the closed-loop pole radius (independent of the phase plot)."""
    num, den, _ = independent_loop(d, c)

    def stable(k: float) -> bool:
        return float(np.max(np.abs(np.roots(np.polyadd(den, k * num))))) < 1.0

    lo, hi = kp, kp * 2.0
    while stable(hi):
        lo, hi = hi, hi * 2.0
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return 20.0 * math.log10(lo / kp)


@pytest.mark.parametrize(("wc_ratio", "rate_hz"), [(3.0, 1000.0), (30.0, 1000.0), (100.0, 1000.0), (3.0, 100.0)])
def test_gain_margin_is_the_distance_to_instability_for_valid_designs(wc_ratio: float, rate_hz: float) -> None:
    d, c = DriveParams(), ControlParams(wc_ratio=wc_ratio, rate_hz=rate_hz)
    assert margins(1.0, d, c).gain_margin_db == pytest.approx(true_gain_margin_db(1.0, d, c), abs=1e-3)


@pytest.mark.parametrize(("wc_ratio", "rate_hz"), [(100.0, 100.0), (100.0, 200.0)])
def test_max_gain_keeps_the_required_gain_margin_when_wc_is_above_nyquist(wc_ratio: float, rate_hz: float) -> None:
    """The gain max_gain certifies keeps its gain margin also with ω_c above Nyquist.

    Valid settings (wc_ratio <= 100, rate_hz >= 1) that put ω_c = 100 ω_N = 11180 rad/s far above the
    Nyquist frequency (314 or 628 rad/s). Tustin folds the ω_c poles next to z = -1, the loop's phase crosses
    -180 deg again near Nyquist, and a margin read at the first crossing only overstates the GM. The gain that
    max_gain certifies for GM >= 6 dB must really tolerate a 6 dB increase (bisection on the pole radius).
    """
    d, c = DriveParams(), ControlParams(wc_ratio=wc_ratio, rate_hz=rate_hz)
    k = max_gain(d, c)
    reported = margins(k, d, c).gain_margin_db
    true = true_gain_margin_db(k, d, c)
    assert true >= c.min_gain_margin_db - 1e-6, (
        f"max_gain = {k:.4g} V/rad: reported GM {reported:.2f} dB, distance to instability {true:.2f} dB"
    )


@pytest.mark.parametrize("kp_xd", [1.0, 0.5, 0.05, 0.02])
def test_decisions_with_the_loop_keyed_caches_equal_a_fresh_search(kp_xd: float) -> None:
    """The margin search is cached on the loop only; every gain choice still gets the exact fresh result."""
    d = DriveParams()
    c = replace(ControlParams(), Kp_xd=kp_xd, integral_wi=3.0)
    decision = schedule_gain(d, c, 0.01)
    limit = max_gain(d, c)  # uncached, on the full control parameters
    assert decision.limit == limit
    assert decision.kp == min(kp_xd / 0.01, limit)
    assert decision.margins == margins(decision.kp, d, c)
    assert without_gain_choice(c) == without_gain_choice(replace(c, Kp_xd=3.0, Kp_schedule="fixed", Kp=7.0))
    assert without_gain_choice(c) != without_gain_choice(replace(c, T_F=2e-3))


def test_a_loop_without_any_allowed_gain_gets_zero_and_infinite_margins() -> None:
    # A huge inertia: the loop's gain is so small that its -180 deg crossings underflow when scaled.
    drive = DriveParams(J=1000.0)
    assert max_gain(drive, ControlParams()) == 0.0
    m = margins(0.0, drive, ControlParams())
    assert m.gain_margin_db == math.inf and m.phase_margin_deg == math.inf
    assert math.isfinite(margins(1.0e-6, drive, ControlParams()).gain_margin_db)

"""Discrete filters (Tustin) and the position controller with its compensation modes (eqs. 6, 7, 9-11).

Reference responses come from scipy (cont2discrete + lfilter), from the Tustin frequency map
s = (2/dt)(z - 1)/(z + 1) (exact at the pre-warped frequency), or from closed forms of Q(s) = 1/(tau s + 1)^2.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from dc_servo_friction.core.controller import (
    FALLBACK_TAU_S,
    MODES,
    PositionController,
    armature_voltage,
)
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.filters import DiscreteTF, QFilter, tustin_tf
from dc_servo_friction.core.lugre import LuGreObserver
from dc_servo_friction.core.params import Config, DriveParams
from dc_servo_friction.core.reference import Trajectory
from dc_servo_friction.core.schedule import controller_tf

RNG_SEED = 20240611


def q_filter_tfs(tau: float) -> dict[int, tuple[list[float], list[float]]]:
    """(num, den) of Q, s Q and s^2 Q with Q = 1/(tau s + 1)^2."""
    den = [tau * tau, 2.0 * tau, 1.0]
    return {0: ([1.0], den), 1: ([1.0, 0.0], den), 2: ([1.0, 0.0, 0.0], den)}


def run_q(tau: float, dt: float, x: np.ndarray) -> np.ndarray:
    q = QFilter(tau, dt)
    return np.array([q.update(float(v)) for v in x])


# --- QFilter ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("tau", "dt"), [(1.0e-3, 1.0e-3), (5.0e-4, 1.0e-3), (5.0e-2, 1.0e-3)])
def test_qfilter_has_unity_dc_gain_and_zero_derivatives_in_steady_state(tau: float, dt: float) -> None:
    y = run_q(tau, dt, np.full(int(60 * tau / dt) + 50, 2.5))
    assert_allclose(y[-1], [2.5, 0.0, 0.0], rtol=1e-10, atol=1e-9)


def test_qfilter_reset_starts_in_the_steady_state_of_the_value() -> None:
    q = QFilter(1.0e-3, 1.0e-3)
    q.reset(3.0)
    for _ in range(5):
        assert_allclose(q.update(3.0), (3.0, 0.0, 0.0), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize(("tau", "dt"), [(1.0e-3, 1.0e-3), (5.0e-4, 1.0e-3), (2.0e-3, 5.0e-4)])
def test_qfilter_outputs_equal_tustin_of_q_sq_and_s2q(tau: float, dt: float) -> None:
    x = np.random.default_rng(RNG_SEED).normal(size=500)
    y = run_q(tau, dt, x)
    for order, (num, den) in q_filter_tfs(tau).items():
        b, a, _ = signal.cont2discrete((num, den), dt, method="bilinear")
        expected = signal.lfilter(np.squeeze(b), a, x)
        assert_allclose(y[:, order], expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)), err_msg=str(order))


def test_qfilter_derivative_outputs_are_the_tustin_derivative_of_the_filtered_output() -> None:
    """The derivative outputs are the Tustin derivatives of the filtered output.

    Tustin maps s to (2/dt)(z-1)/(z+1): the mean of two derivative samples is the finite difference,
    (y'_k + y'_{k-1})/2 = (y_k - y_{k-1})/dt, for the first and for the second derivative.
    """
    dt = 1.0e-3
    x = np.random.default_rng(RNG_SEED + 1).normal(size=400)
    y = run_q(1.0e-3, dt, x)
    for lo, hi in ((0, 1), (1, 2)):
        lhs = 0.5 * (y[1:, hi] + y[:-1, hi])
        rhs = np.diff(y[:, lo]) / dt
        assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-9 * np.max(np.abs(rhs)))


def test_qfilter_ramp_response_matches_the_analytic_q_response() -> None:
    """The Q filter's ramp response is the analytic one to O((dt/tau)^2).

    Ramp x = c t through Q = 1/(tau s + 1)^2 (closed forms, e = exp(-t/tau)):
    Q x = c (t - 2 tau + (t + 2 tau) e),  s Q x = c (1 - (1 + t/tau) e),  s^2 Q x = c t e / tau^2.
    Tustin's error is O((dt/tau)^2) = 1e-4 at dt = tau/100.
    """
    tau, dt, c = 1.0e-3, 1.0e-5, 2.0
    t = np.arange(2000) * dt
    y = run_q(tau, dt, c * t)
    e = np.exp(-t / tau)
    analytic = np.column_stack([c * (t - 2 * tau + (t + 2 * tau) * e), c * (1 - (1 + t / tau) * e), c * t * e / tau**2])
    for k in range(3):
        scale = np.max(np.abs(analytic[:, k]))
        assert_allclose(y[:, k], analytic[:, k], atol=2e-4 * scale, err_msg=str(k))
    # After the transient the filtered ramp lags by exactly 2 tau and its derivative is the slope c.
    assert_allclose(y[-1, :2], [c * (t[-1] - 2 * tau), c], rtol=1e-4)


@pytest.mark.parametrize("f_hz", [5.0, 50.0, 200.0])
def test_qfilter_sine_steady_state_is_q_at_the_prewarped_frequency(f_hz: float) -> None:
    """The sine steady state of each output is exact at the pre-warped frequency.

    Tustin is exact at ω_a = (2/dt) tan(ω dt/2): the steady-state sine gain of each output is
    (j ω_a)^n Q(j ω_a) exactly (a least-squares fit of cos/sin over whole periods).
    """
    tau, dt = 1.0e-3, 1.0e-3
    w = 2.0 * math.pi * f_hz
    n = 4000
    t = np.arange(n) * dt
    y = run_q(tau, dt, np.sin(w * t))
    wa = 2.0 / dt * math.tan(w * dt / 2.0)
    tail = slice(n // 2, n)
    basis = np.column_stack([np.sin(w * t[tail]), np.cos(w * t[tail])])
    for order in range(3):
        (a_s, a_c), *_ = np.linalg.lstsq(basis, y[tail, order], rcond=None)
        measured = complex(a_s, a_c)  # y = Im(H e^{jωt}) = Re(H) sin + Im(H) cos
        expected = (1j * wa) ** order / (1j * wa * tau + 1.0) ** 2
        assert_allclose(measured, expected, rtol=1e-9, err_msg=str(order))


@pytest.mark.parametrize(("tau", "dt"), [(0.0, 1.0e-3), (-1.0, 1.0e-3), (math.nan, 1.0e-3), (1.0e-3, 0.0)])
def test_qfilter_rejects_bad_time_constants(tau: float, dt: float) -> None:
    with pytest.raises(ValueError, match=r"tau_q|dt_s"):
        QFilter(tau, dt)


# --- DiscreteTF and tustin_tf ---------------------------------------------------------------------------


def controller_coefficients(config: Config) -> tuple[list[float], list[float]]:
    num, den = controller_tf(config.nominal_drive, config.control)
    return tustin_tf(num, den, config.control.dt_s)


FILTERS = {
    "controller_HR_Hinv": controller_coefficients(Config()),
    "first_order": tustin_tf([1.0], [1.0e-2, 1.0], 1.0e-3),
    "second_order": tustin_tf([1.0, 3.0], [1.0e-4, 2.0e-2, 1.0], 1.0e-3),
    "fourth_order": tustin_tf([1.0], np.polymul([1.0e-4, 1.0e-2, 1.0], [1.0e-4, 2.0e-2, 1.0]).tolist(), 1.0e-3),
    "static": ([0.5], [1.0]),
}


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_discrete_tf_matches_scipy_lfilter(name: str) -> None:
    b, a = FILTERS[name]
    x = np.random.default_rng(RNG_SEED + 2).normal(size=600)
    f = DiscreteTF(b, a)
    y = np.array([f.update(float(v)) for v in x])
    expected = signal.lfilter(b, a, x)
    assert_allclose(y, expected, rtol=1e-10, atol=1e-12 * np.max(np.abs(expected)))


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_discrete_tf_reset_holds_the_steady_state_of_a_constant(name: str) -> None:
    b, a = FILTERS[name]
    f = DiscreteTF(b, a)
    f.reset(1.5)
    dc = sum(b) / sum(a)
    assert_allclose(f.dc_gain(), dc, rtol=1e-15)
    assert_allclose([f.update(1.5) for _ in range(10)], dc * 1.5, rtol=1e-10)


def test_discrete_tf_rejects_malformed_coefficients() -> None:
    with pytest.raises(ValueError, match="len"):
        DiscreteTF([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="a\\[0\\]"):
        DiscreteTF([1.0, 2.0], [2.0, 1.0])


@pytest.mark.parametrize("dt", [1.0e-4, 1.0e-3, 1.0e-2])
def test_tustin_tf_is_scipy_bilinear_and_keeps_the_dc_gain(dt: float) -> None:
    num, den = [2.0, 3.0], [1.0e-4, 3.0e-2, 1.5]
    b, a = tustin_tf(num, den, dt)
    bd, ad, _ = signal.cont2discrete((num, den), dt, method="bilinear")
    assert a[0] == 1.0
    assert_allclose(b, np.squeeze(bd) / ad[0], rtol=1e-12)
    assert_allclose(a, ad / ad[0], rtol=1e-12)
    assert_allclose(sum(b) / sum(a), 3.0 / 1.5, rtol=1e-12)


# --- PositionController ----------------------------------------------------------------------------------


def test_armature_voltage_is_eq9() -> None:
    d = DriveParams()
    assert armature_voltage(d, 0.5, 100.0, 3.0) == pytest.approx(2.0 * 0.5 + 4.0e-3 * 100.0 + 0.1 * 3.0, rel=1e-15)


def test_mode_none_is_kp_through_tustin_of_hr_hinv() -> None:
    cfg = Config.from_values({"compensation.mode": "none"})
    kp = 7.0
    ctrl = PositionController(cfg, kp)
    rng = np.random.default_rng(RNG_SEED + 3)
    ref, theta = rng.normal(scale=1e-2, size=300), rng.normal(scale=1e-2, size=300)
    outs = [ctrl.step(float(r), float(th), 0.0, 0.0) for r, th in zip(ref, theta, strict=True)]
    b, a = controller_coefficients(cfg)
    expected = signal.lfilter(b, a, kp * (ref - theta))
    assert_allclose([o.u_ctrl for o in outs], expected, rtol=1e-10, atol=1e-14)
    assert_allclose([o.voltage for o in outs], expected, rtol=1e-10, atol=1e-14)
    assert all(o.u_comp == 0.0 for o in outs)
    assert_allclose([o.error for o in outs], ref - theta, rtol=1e-15)


@pytest.mark.parametrize("mode", MODES)
def test_controller_output_is_clamped_to_the_voltage_limit(mode: str) -> None:
    cfg = Config.from_values({"compensation.mode": mode, "drive.voltage_limit": 12.0})
    ctrl = PositionController(cfg, 10.0)
    up = ctrl.step(100.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert up.voltage == 12.0
    assert up.saturated
    ctrl.reset()
    down = ctrl.step(-100.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert down.voltage == -12.0


@pytest.mark.parametrize("mode", MODES)
def test_non_finite_measurement_gives_zero_volts(mode: str) -> None:
    ctrl = PositionController(Config.from_values({"compensation.mode": mode}), 10.0)
    out = ctrl.step(0.0, math.nan, 0.0, 0.0, 0.0, 0.0)
    assert out.voltage == 0.0
    assert out.saturated


def test_unknown_mode_is_refused_with_the_choices() -> None:
    with pytest.raises(ValueError) as info:
        PositionController(Config(), 10.0, mode="magic")
    msg = str(info.value)
    assert "compensation.mode" in msg
    assert "'magic'" in msg
    for mode in MODES:
        assert mode in msg


@pytest.mark.parametrize("kp", [0.0, -1.0, math.nan, math.inf])
def test_bad_gain_is_refused(kp: float) -> None:
    with pytest.raises(ValueError, match="Kp"):
        PositionController(Config(), kp)


def test_inverse_model_measured_source_estimates_r_a_times_current_at_constant_speed() -> None:
    """Eqs. 9-10 at constant ω and i (d/dt = 0): û_A - u_A0 = (R_A i + K_phi ω) - K_phi ω = R_A i.

    (With u_hat_source = command, û_A is the commanded voltage; that path is checked in closed loop by
    test_compensation_estimates_the_load_voltage_and_removes_its_error.)
    """
    cfg = Config.from_values({"compensation.mode": "inverse_model", "compensation.u_hat_source": "measured"})
    ctrl = PositionController(cfg, 1.0)
    for _ in range(200):
        out = ctrl.step(0.0, 0.0, 5.0, 0.3)
    assert_allclose(out.u_comp, cfg.drive.R_A * 0.3, rtol=1e-9)


def test_model_following_with_the_model_equal_to_the_drive_adds_nothing() -> None:
    ctrl = PositionController(Config.from_values({"compensation.mode": "model_following"}), 10.0)
    rng = np.random.default_rng(RNG_SEED + 4)
    for w, i in rng.normal(size=(100, 2)):
        out = ctrl.step(0.01, 0.0, float(w), float(i), float(w), float(i))
        assert out.u_comp == 0.0
        assert not out.fallback


def test_model_following_fades_out_when_the_model_is_lost() -> None:
    """Without model samples u_comp decays by exp(-dt/FALLBACK_TAU_S) per period: no voltage jump."""
    cfg = Config.from_values({"compensation.mode": "model_following"})
    ctrl = PositionController(cfg, 10.0)
    for _ in range(300):
        last = ctrl.step(0.0, 0.0, 0.0, 0.5, 0.0, 0.0)
    assert last.u_comp != 0.0
    fade = math.exp(-cfg.control.dt_s / FALLBACK_TAU_S)
    prev = last.u_comp
    for _ in range(50):
        out = ctrl.step(0.0, 0.0, 0.0, 0.5, None, None)
        assert out.fallback
        assert_allclose(out.u_comp, prev * fade, rtol=1e-12)
        assert abs(out.u_comp - prev) <= abs(prev) * cfg.control.dt_s / FALLBACK_TAU_S
        prev = out.u_comp


def test_integral_baseline_does_not_wind_up_while_saturated() -> None:
    """The PI baseline does not wind up while the output is saturated.

    Conditional integration: the integral grows only on the first (unsaturated) sample of a large
    error, so after the error vanishes the output settles at Kp * ω_i * e_0 * dt (C has unity DC gain);
    a winding-up integrator would hold Kp * ω_i * e_0 * N dt.
    """
    cfg = Config.from_values({"compensation.mode": "integral", "control.integral_wi": 10.0})
    kp, e0, dt = 10.0, 5.0, cfg.control.dt_s
    ctrl = PositionController(cfg, kp)
    outs = [ctrl.step(e0, 0.0, 0.0, 0.0) for _ in range(500)]
    assert all(o.saturated for o in outs)
    for _ in range(3000):
        out = ctrl.step(0.0, 0.0, 0.0, 0.0)
    assert_allclose(out.u_ctrl, kp * 10.0 * e0 * dt, rtol=1e-9)


def test_integral_baseline_integrates_a_small_error() -> None:
    """Unsaturated PI: Kp (e + ω_i ∫e dt) through C; with a constant error the output ramps at Kp ω_i e."""
    cfg = Config.from_values({"compensation.mode": "integral", "control.integral_wi": 10.0})
    ctrl = PositionController(cfg, 10.0)
    outs = [ctrl.step(1.0e-3, 0.0, 0.0, 0.0).u_ctrl for _ in range(2000)]
    slope = (outs[-1] - outs[-1001]) / (1000 * cfg.control.dt_s)
    assert_allclose(slope, 10.0 * 10.0 * 1.0e-3, rtol=1e-9)


@pytest.mark.parametrize("factor", [0.7, 1.0, 1.3])
def test_lugre_feedforward_cancels_the_predicted_friction_in_volts(factor: float) -> None:
    """u_comp = R_A F_hat / K_phi with F_hat from a LuGre model of the drive (Fc, Fs, alpha2 scaled by the factor)."""
    cfg = Config.from_values({"compensation.mode": "lugre_feedforward", "compensation.lugre_factor": factor})
    fr = cfg.friction
    obs = LuGreObserver(replace(fr, Fc=fr.Fc * factor, Fs=fr.Fs * factor, alpha2=fr.alpha2 * factor), cfg.control.dt_s)
    ctrl = PositionController(cfg, 10.0)
    d = cfg.nominal_drive
    for w in 0.05 * np.sin(np.linspace(0.0, 20.0, 400)):
        out = ctrl.step(0.0, 0.0, float(w), 0.0)
        assert_allclose(out.u_comp, d.R_A * obs.update(float(w)) / d.K_phi, rtol=1e-12, atol=1e-15)


def test_lugre_feedforward_believes_no_friction_when_friction_is_disabled() -> None:
    """friction.enabled = false: the plant has none, and the baseline built from the same config believes none."""
    on = PositionController(Config.from_values({"compensation.mode": "lugre_feedforward"}), 10.0)
    off_cfg = Config.from_values({"compensation.mode": "lugre_feedforward", "friction.enabled": False})
    off = PositionController(off_cfg, 10.0)
    plain = PositionController(Config.from_values({"compensation.mode": "none", "friction.enabled": False}), 10.0)
    for w in 0.05 * np.sin(np.linspace(0.0, 20.0, 200)):
        row = (1.0e-3, 0.0, float(w), 0.1)
        assert on.step(*row).u_comp != 0.0 or w == 0.0
        got, want = off.step(*row), plain.step(*row)
        assert got.u_comp == 0.0
        assert got.voltage == want.voltage


@pytest.mark.parametrize("mode", MODES)
def test_reset_forgets_every_state(mode: str) -> None:
    cfg = Config.from_values({"compensation.mode": mode})
    rng = np.random.default_rng(RNG_SEED + 5)
    inputs = rng.normal(scale=[1e-2, 1e-2, 1.0, 0.5, 1.0, 0.5], size=(50, 6)).tolist()
    fresh = PositionController(cfg, 10.0)
    expected = [fresh.step(*row) for row in inputs]
    used = PositionController(cfg, 10.0)
    for row in rng.normal(size=(30, 6)).tolist():
        used.step(*row)
    used.reset()
    assert [used.step(*row) for row in inputs] == expected


# --- compensation against a constant load torque (closed loop, friction off) ------------------------------


def load_run(mode: str, source: str = "command") -> tuple[np.ndarray, np.ndarray, Config]:
    """Friction-free drive with a constant external torque, regulated at θ_ref = 0 with a fixed Kp = 10."""
    cfg = Config.from_values(
        {
            "friction.enabled": False,
            "drive.external_torque": 0.01,
            "control.Kp_schedule": "fixed",
            "control.Kp": 10.0,
            "compensation.mode": mode,
            "compensation.u_hat_source": source,
        }
    )
    n = 4000
    t = np.arange(n) * cfg.control.dt_s
    res = simulate(cfg, trajectory=Trajectory(t, np.zeros(n), np.zeros(n)))
    return res.signals["error"], res.signals["u_comp"], cfg


def test_without_compensation_a_load_torque_leaves_the_p_loop_error() -> None:
    """Type-1 loop, load at the plant input: u_ctrl = Kp e = R_A T / K_phi at rest, e = R_A T / (K_phi Kp)."""
    err, _, cfg = load_run("none")
    d = cfg.drive
    assert_allclose(err[-1], d.R_A * d.external_torque / (d.K_phi * 10.0), rtol=1e-6)


@pytest.mark.parametrize(
    ("mode", "source"), [("inverse_model", "command"), ("inverse_model", "measured"), ("model_following", "command")]
)
def test_compensation_estimates_the_load_voltage_and_removes_its_error(mode: str, source: str) -> None:
    """Eqs. 9-10 at rest: û_A - u_A0 = R_A i = R_A T / K_phi, so u_ctrl = 0 and the error vanishes."""
    err, u_comp, cfg = load_run(mode, source)
    d = cfg.drive
    assert_allclose(u_comp[-1], d.R_A * d.external_torque / d.K_phi, rtol=1e-6)
    p_loop_error = d.R_A * d.external_torque / (d.K_phi * 10.0)
    assert abs(err[-1]) < 1e-6 * p_loop_error

"""Offline engine: hold semantics, friction-off identity with the no-load model, and the acceptance numbers.

The acceptance checks are numbers, not timings:
* at the defaults on ``paper`` the default compensation mode cuts the RMS tracking error >= 10x vs ``none``;
* no mode diverges at any amplitude of ``reference.SCALES``.
The second one runs 5 modes x 5 scales over the full 12.6 s reference (25 runs, ~0.25 s each on this
machine); it is kept complete because divergence at one scale is exactly what it must catch. Runs are
cached per (mode, amplitude) and shared by the tests of this module.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dc_servo_friction.analysis.metrics import compute
from dc_servo_friction.core.controller import MODES
from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.engine import SIGNALS, RunResult, simulate, with_overrides
from dc_servo_friction.core.noload import NoLoadLoop
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import SCALES


@functools.cache
def run(mode: str, amplitude: float = 1.0e-2) -> RunResult:
    """Defaults on ``paper`` with this mode and amplitude (cached)."""
    return simulate(with_overrides(Config(), compensation={"mode": mode}, reference={"amplitude": amplitude}))


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


# --- acceptance ------------------------------------------------------------------------------------------


def test_default_mode_cuts_the_rms_error_tenfold_against_none_on_paper() -> None:
    default_mode = Config().compensation.mode
    assert default_mode != "none"
    base = run("none").signals
    comp = run(default_mode).signals
    e_none = rms(base["reference"] - base["theta"])
    e_comp = rms(comp["reference"] - comp["theta"])
    ratio = e_none / e_comp
    assert ratio >= 10.0, f"{default_mode}: RMS {e_comp:.3e} rad vs none {e_none:.3e} rad: only {ratio:.1f}x"


def test_without_compensation_the_drive_sticks_on_paper() -> None:
    """Without compensation the drive sticks, as a closed form: the P loop never beats stiction on ``paper``.

    Break-away needs a steady torque K_phi u / R_A above Fs, i.e. |u| > R_A Fs / K_phi = 0.6 V; the P loop's
    command stays far below it (Kp A ~ 0.1 V at stable gains), so the shaft stays on the bristle spring,
    |θ| < Fs / sigma0 = 3e-5 rad, and the tracking error is the reference itself: RMS e = RMS θ_ref = A/sqrt(2).
    """
    res = run("none")
    s, cfg = res.signals, res.config
    breakaway_v = cfg.drive.R_A * cfg.friction.Fs / cfg.drive.K_phi
    u_max = float(np.max(np.abs(s["voltage"])))
    if u_max >= breakaway_v:
        pytest.skip(f"defaults changed: the P loop reaches {u_max:.3g} V >= break-away {breakaway_v:.3g} V")
    assert np.max(np.abs(s["theta"])) < cfg.friction.Fs / cfg.friction.sigma0
    assert_allclose(rms(s["reference"] - s["theta"]), rms(s["reference"]), rtol=2e-3)
    assert_allclose(rms(s["reference"]) / 1.0e-2, 1.0 / math.sqrt(2.0), rtol=1e-3)


@pytest.mark.parametrize("amplitude", SCALES)
@pytest.mark.parametrize("mode", MODES)
def test_no_mode_diverges_at_any_scale(mode: str, amplitude: float) -> None:
    """Finite signals and a bounded error: max |θ_ref - θ| <= 3 A.

    A drive that does not move at all has max error A; a loop that tracks poorly or slips past a
    reversal stays within a small multiple of it. An unstable or saturating loop runs to many times A
    (24 V of limit at Kp <= 12 V/rad is > 2 rad of command), so 3 A separates the two.
    """
    res = run(mode, amplitude)
    s = res.signals
    for name in ("theta", "omega", "current", "voltage", "model_theta", "friction_torque"):
        assert np.all(np.isfinite(s[name])), name
    err = np.abs(s["reference"] - s["theta"])
    assert err.max() <= 3.0 * amplitude, (
        f"{mode} at A = {amplitude:g} rad: max |e| = {err.max():.3e} rad = {err.max() / amplitude:.1f} A, "
        f"RMS = {rms(err) / amplitude:.2f} A, Kp = {res.gain.kp:.4g} V/rad"
    )
    # The no-load model itself tracks the reference (it is the loop the margins certify).
    model_err = np.abs(s["reference"] - s["model_theta"])
    assert model_err.max() <= 0.5 * amplitude


# --- friction off: the real loop is the no-load loop --------------------------------------------------------


@pytest.mark.parametrize(
    ("mode", "source", "tolerance_rad"),
    [
        ("none", "measured", 1.0e-9),
        ("model_following", "command", 1.0e-9),
        # The observer differentiates sampled velocity with Tustin Q filters, which is not the exact inverse
        # of the ZOH-sampled drive: without friction it leaves a small residual u_comp (measured here:
        # 1.9e-4 V and 4.3e-6 rad for `command`, 1.9e-5 V and 3.7e-7 rad for `measured`).
        ("inverse_model", "command", 1.0e-5),
        ("inverse_model", "measured", 1.0e-6),
    ],
)
def test_friction_off_the_drive_equals_the_no_load_model(mode: str, source: str, tolerance_rad: float) -> None:
    """Without friction the real loop reproduces the no-load loop.

    friction.enabled = false, nominal factors 1, external torque 0: the real drive is the no-load model.
    With no compensation, or model_following (whose inputs are then identical), the real loop equals the
    model loop to 1e-9 rad. The inverse_model observer keeps only its discretisation residual, which must
    stay below 1e-3 of the amplitude (the bound per source is in the parametrisation).

    ``integral`` and ``lugre_feedforward`` are different controllers (PI; a LuGre model that predicts
    friction the drive does not have) and are not expected to equal the P loop.
    """
    cfg = Config.from_values(
        {
            "friction.enabled": False,
            "drive.external_torque": 0.0,
            "compensation.mode": mode,
            "compensation.u_hat_source": source,
            "reference.duration": 4.0,
        }
    )
    s = simulate(cfg).signals
    dev = np.abs(s["theta"] - s["model_theta"])
    assert dev.max() <= tolerance_rad, (
        f"{mode}/{source}: max |θ - θ_0| = {dev.max():.3e} rad, max |u_comp| = {np.abs(s['u_comp']).max():.3e} V"
    )
    if tolerance_rad <= 1.0e-9:
        assert_allclose(s["omega"], s["model_omega"], atol=1e-7)


# --- sampling and hold semantics ----------------------------------------------------------------------------


def short_config(mode: str = "inverse_model") -> Config:
    return Config.from_values({"compensation.mode": mode, "reference.duration": 0.5})


@pytest.mark.parametrize("mode", ["inverse_model", "model_following", "lugre_feedforward"])
def test_drive_applies_the_previous_command_over_each_period(mode: str) -> None:
    """The drive runs each period with the command computed one sample earlier.

    Sample k is taken, u_k is computed from it, and [t_k, t_k+1] runs with u_{k-1} held (u_{-1} = 0):
    replaying the recorded voltages delayed by one period through a fresh drive reproduces every sample.
    """
    cfg = short_config(mode)
    s = simulate(cfg).signals
    drive = DcDrive(cfg.drive, cfg.friction, cfg.control.dt_s)
    applied = np.concatenate([[0.0], s["voltage"][:-1]])
    th, w, i, f = [], [], [], []
    for u in applied:
        th.append(drive.theta)
        w.append(drive.omega)
        i.append(drive.current)
        drive.step(float(u))
        f.append(drive.friction_torque)
    assert_allclose(s["theta"], th, rtol=0, atol=0)
    assert_allclose(s["omega"], w, rtol=0, atol=0)
    assert_allclose(s["current"], i, rtol=0, atol=0)
    assert_allclose(s["friction_torque"], f, rtol=0, atol=0)


def test_recorded_model_signals_are_the_no_load_loop() -> None:
    cfg = short_config()
    res = simulate(cfg)
    s = res.signals
    loop = NoLoadLoop(cfg, res.gain.kp)
    steps = [loop.step(float(r)) for r in s["reference"]]
    assert_allclose(s["model_theta"], [m.state.theta for m in steps], rtol=0, atol=0)
    assert_allclose(s["model_voltage"], [m.voltage for m in steps], rtol=0, atol=0)


def test_recorded_command_is_the_limited_sum_of_control_and_compensation() -> None:
    cfg = short_config()
    s = simulate(cfg).signals
    lim = cfg.drive.voltage_limit
    assert_allclose(s["voltage"], np.clip(s["u_ctrl"] + s["u_comp"], -lim, lim), rtol=1e-15, atol=1e-15)
    assert_allclose(s["error"], s["reference"] - s["theta"], rtol=0, atol=0)


def test_run_result_reports_signals_times_and_gain() -> None:
    cfg = short_config()
    calls: list[float] = []
    res = simulate(cfg, progress=calls.append)
    n = 501
    assert set(res.signals) == set(SIGNALS)
    assert all(v.shape == (n,) for v in res.signals.values())
    assert_allclose(res.signals["t"], np.arange(n) * 1.0e-3, rtol=1e-12)
    assert res.sim_time_s == pytest.approx(n * 1.0e-3, rel=1e-12)
    assert res.wall_time_s > 0.0
    assert res.realtime_factor == pytest.approx(res.sim_time_s / res.wall_time_s, rel=1e-12)
    assert 9 <= len(calls) <= 12
    assert calls == sorted(calls)
    # The last report must be 1.0 (the CLI's progress line ends its line only then), also when the
    # number of samples is not a multiple of ten (501 here; 12567 for the paper reference).
    assert calls[-1] == 1.0
    assert res.gain.kp > 0.0


def test_metrics_of_a_run_agree_with_a_direct_computation() -> None:
    res = run("inverse_model")
    s = res.signals
    cfg = res.config
    m = compute(s, cfg.analysis.stuck_velocity)
    err = s["reference"] - s["theta"]
    assert_allclose(m.rms_error_rad, rms(err), rtol=1e-12)
    assert_allclose(m.max_error_rad, np.max(np.abs(err)), rtol=1e-15)
    assert_allclose(m.final_error_rad, abs(err[-1]), rtol=1e-15)
    assert_allclose(m.model_rms_error_rad, rms(s["theta"] - s["model_theta"]), rtol=1e-12)
    v = cfg.analysis.stuck_velocity
    stuck = (np.abs(s["reference_velocity"]) >= v) & (np.abs(s["omega"]) < v)
    assert_allclose(m.stuck_fraction, np.mean(stuck), rtol=1e-15)
    assert_allclose(m.saturated_fraction, np.mean(s["saturated"] > 0.5), rtol=1e-15)
    assert m.samples == s["t"].size

"""The DC drive of eq. 4: no-load response against the transfer function of eq. 5, limits, safe inputs.

With friction disabled the drive is the linear system of eq. 4 with T_load = 0, whose transfer functions
follow from eq. 5:

    ω/u = 1 / (K_phi (T_m T_A s^2 + T_m s + 1)),  θ/u = ω/u / s,  i/u = (J s / K_phi) ω/u.

The drive holds each voltage over a period (zero-order hold), so at the sample instants its response to
a held step is the continuous step response exactly: both sides below are exact, and the tolerance
(rtol 1e-9, atol 1e-12 in the signal's unit) only absorbs rounding — 1000x tighter than the 1e-6 asked
of the no-load model.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from dc_servo_friction.core.drive import DcDrive, discretize_linear
from dc_servo_friction.core.params import DriveParams, FrictionParams

NO_FRICTION = FrictionParams(enabled=False)

DRIVES = {
    "default": DriveParams(),
    "slow_inductive": DriveParams(R_A=0.5, L_A=2.0e-2, K_phi=0.05, J=1.0e-3),
    "fast_resistive": DriveParams(R_A=8.0, L_A=1.0e-4, K_phi=0.3, J=5.0e-5),
}


def eq5_transfer_functions(d: DriveParams) -> dict[str, tuple[list[float], list[float]]]:
    """(num, den) of θ/u, ω/u and i/u from eq. 5, written from the paper's symbols."""
    tm = d.J * d.R_A / d.K_phi**2
    ta = d.L_A / d.R_A
    den_w = [d.K_phi * tm * ta, d.K_phi * tm, d.K_phi]
    return {
        "theta": ([1.0], [*den_w, 0.0]),
        "omega": ([1.0], den_w),
        "current": ([d.J / d.K_phi, 0.0], den_w),
    }


def run_held(drive: DcDrive, voltages: np.ndarray) -> dict[str, np.ndarray]:
    """Sample (θ, ω, i) at t_k, then hold u_k over [t_k, t_k+1]."""
    out: dict[str, list[float]] = {"theta": [], "omega": [], "current": []}
    for u in voltages:
        out["theta"].append(drive.theta)
        out["omega"].append(drive.omega)
        out["current"].append(drive.current)
        drive.step(float(u))
    return {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.parametrize("name", sorted(DRIVES))
@pytest.mark.parametrize("dt_s", [1.0e-3, 1.0e-4])
def test_no_load_step_response_matches_transfer_function_of_eq5(name: str, dt_s: float) -> None:
    d = replace(DRIVES[name], voltage_limit=100.0, current_limit=100.0)
    drive = DcDrive(d, NO_FRICTION, dt_s)
    n = 400
    t = np.arange(n) * dt_s
    u = 1.0  # [V]; keeps |i| well below the limit
    got = run_held(drive, np.full(n, u))
    for sig, (num, den) in eq5_transfer_functions(d).items():
        _, y = signal.step(signal.lti(num, den), T=t)
        scale = float(np.max(np.abs(y)))
        assert_allclose(got[sig], u * y, rtol=1e-9, atol=1e-9 * scale, err_msg=sig)


@pytest.mark.parametrize("name", sorted(DRIVES))
def test_no_load_response_to_held_voltages_matches_zoh_discretisation_of_eq5(name: str) -> None:
    """A random held voltage sequence: the drive equals scipy's ZOH model of eq. 5 (cont2discrete + dlsim)."""
    d = replace(DRIVES[name], voltage_limit=100.0, current_limit=100.0)
    dt_s = 1.0e-3
    rng = np.random.default_rng(7)
    u = rng.uniform(-3.0, 3.0, 300)
    got = run_held(DcDrive(d, NO_FRICTION, dt_s), u)
    for sig, (num, den) in eq5_transfer_functions(d).items():
        bd, ad, _ = signal.cont2discrete((num, den), dt_s, method="zoh")
        _, y = signal.dlsim((np.trim_zeros(np.squeeze(bd), "f"), ad, dt_s), u)
        scale = float(np.max(np.abs(y)))
        assert_allclose(got[sig], y[:, 0], rtol=1e-9, atol=1e-9 * scale, err_msg=sig)


def test_no_load_dc_gain_is_one_over_k_phi() -> None:
    """Eq. 5 at s = 0: ω_ss = u / K_phi, i_ss = 0."""
    d = DriveParams()
    drive = DcDrive(d, NO_FRICTION, 1.0e-3)
    for _ in range(2000):  # 50 Tm
        drive.step(2.0)
    assert_allclose(drive.omega, 2.0 / d.K_phi, rtol=1e-12)
    assert abs(drive.current) < 1e-12


def test_discretize_linear_is_the_zoh_of_eq4_state_space() -> None:
    d = DriveParams()
    damping, h = 0.3, 1.0e-4
    a = np.array([[0.0, 1.0, 0.0], [0.0, -damping / d.J, d.K_phi / d.J], [0.0, -d.K_phi / d.L_A, -d.R_A / d.L_A]])
    b = np.array([[0.0, 0.0], [0.0, -1.0 / d.J], [1.0 / d.L_A, 0.0]])
    ad, bd, *_ = signal.cont2discrete((a, b, np.eye(3), np.zeros((3, 2))), h, method="zoh")
    m = np.asarray(discretize_linear(d, damping, h))
    assert_allclose(m[:, :3], ad, rtol=1e-12, atol=1e-15)
    assert_allclose(m[:, 3:], bd, rtol=1e-12, atol=1e-15)


def test_voltage_limit_clamps_the_applied_voltage() -> None:
    d = DriveParams()
    drive = DcDrive(d, NO_FRICTION, 1.0e-3)
    drive.step(100.0)
    assert drive.applied_voltage == d.voltage_limit
    assert drive.voltage_saturated
    drive.step(-100.0)
    assert drive.applied_voltage == -d.voltage_limit
    drive.step(1.0)
    assert drive.applied_voltage == 1.0
    assert not drive.voltage_saturated


@pytest.mark.parametrize("friction", [NO_FRICTION, FrictionParams()], ids=["no_load", "lugre"])
def test_current_limit_holds_the_armature_current(friction: FrictionParams) -> None:
    """24 V on a motor at rest asks for 12 A; the power stage holds |i_A| <= 5 A."""
    d = DriveParams()
    drive = DcDrive(d, friction, 1.0e-3)
    currents = []
    flags = []
    for _ in range(50):
        drive.step(24.0)
        currents.append(drive.current)
        flags.append(drive.current_saturated)
    assert max(abs(c) for c in currents) <= d.current_limit
    assert max(currents) == d.current_limit
    assert any(flags[:3])  # i reaches 5 A within about one T_A = 2 ms
    assert all(math.isfinite(c) for c in currents)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_voltage_applies_zero_volts(bad: float) -> None:
    drive = DcDrive(DriveParams(), FrictionParams(), 1.0e-3)
    drive.step(bad)
    assert drive.applied_voltage == 0.0
    assert (drive.theta, drive.omega, drive.current, drive.z) == (0.0, 0.0, 0.0, 0.0)


def test_external_torque_decelerates_like_eq4() -> None:
    """No friction, constant external torque T, u = 0: steady state K_phi i = T with ω = -R_A T / K_phi^2."""
    d = DriveParams(external_torque=0.01)
    drive = DcDrive(d, NO_FRICTION, 1.0e-3)
    for _ in range(2000):
        drive.step(0.0)
    assert_allclose(drive.current, d.external_torque / d.K_phi, rtol=1e-12)
    assert_allclose(drive.omega, -d.R_A * d.external_torque / d.K_phi**2, rtol=1e-12)


def test_reset_sets_the_state_and_sample_reports_it() -> None:
    drive = DcDrive(DriveParams(), FrictionParams(), 1.0e-3)
    drive.step(5.0)
    drive.reset(theta=1.0, omega=2.0, current=0.5, z=1.0e-6)
    s = drive.sample()
    assert (s.theta, s.omega, s.current) == (1.0, 2.0, 0.5)
    assert drive.z == 1.0e-6
    assert drive.friction_torque == 0.0


@pytest.mark.parametrize("dt_s", [0.0, -1.0e-3, math.nan, math.inf])
def test_drive_rejects_a_bad_period(dt_s: float) -> None:
    with pytest.raises(ValueError, match="dt_s"):
        DcDrive(DriveParams(), FrictionParams(), dt_s)


def test_drive_rejects_zero_substeps() -> None:
    with pytest.raises(ValueError, match="substeps"):
        DcDrive(DriveParams(), FrictionParams(), 1.0e-3, substeps=0)

"""Offline fault injection: bumpless resume after a stall, a blocked drive, lost and late commands.

The loop of core.faults is the real-time drive's command path (core.timing.CommandLatch) around the
engine's core objects; these tests pin its numbers, so the safety logic is tested without timing.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dc_servo_friction.core.controller import PositionController
from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.engine import gain_for, simulate
from dc_servo_friction.core.faults import Fault, FaultPlan, parse_fault, post_fault_metrics, simulate_faults
from dc_servo_friction.core.names import U_HAT_SOURCES
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import sample

TIMEOUT_S = 0.05  # the schema default of timing.command_timeout


def config(source: str, **extra: object) -> Config:
    """inverse_model with this u_hat source over 5.5 s of the paper reference."""
    values: dict[str, object] = {
        "compensation.mode": "inverse_model",
        "compensation.u_hat_source": source,
        "reference.duration": 5.5,
    }
    values.update(extra)
    return Config.from_values(values)  # type: ignore[arg-type]


@functools.cache
def faulted(source: str, fault: str) -> tuple[dict[str, float], dict[str, object]]:
    faults = [parse_fault(fault)]
    result = simulate_faults(config(source), faults, TIMEOUT_S)
    return post_fault_metrics(result, faults), result.meta


@pytest.mark.parametrize("source", U_HAT_SOURCES)
def test_without_faults_the_loop_equals_the_offline_engine(source: str) -> None:
    cfg = config(source, **{"reference.duration": 1.0})
    ref = simulate(cfg).signals
    got = simulate_faults(cfg, [], TIMEOUT_S).signals
    for name in ("theta", "omega", "current", "voltage", "u_comp", "error", "friction_torque", "model_theta"):
        assert_allclose(got[name], ref[name], rtol=0.0, atol=1e-12, err_msg=name)
    # The drive applied each command one period after it was computed.
    assert_allclose(got["applied_voltage"][1:], ref["voltage"][:-1], rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("source", U_HAT_SOURCES)
@pytest.mark.parametrize("fault", ["stall@2.3:2.0", "block@2.3:2.0", "drop@2.3:2.0", "delay@2.3:2.0:0.08"])
def test_resume_after_a_two_second_fault_is_bumpless(source: str, fault: str) -> None:
    m, meta = faulted(source, fault)
    assert int(meta["safe_ticks"]) > 1900  # type: ignore[call-overload]  # the drive really held 0 V
    assert m["post_fault_max_voltage_v"] <= 3.0
    assert m["post_fault_max_error_rad"] <= 1.1 * m["fault_end_error_rad"]
    assert m["fault_end_error_rad"] > 1e-3  # the reference moved on during the fault


def test_a_short_delay_is_held_not_safe() -> None:
    # 10 ms late commands are below the 50 ms timeout: held (late), never 0 V.
    m, meta = faulted("command", "delay@2.3:0.5:0.01")
    assert meta["safe_ticks"] == 0
    assert m["post_fault_max_voltage_v"] <= 3.0


def blocked_commands(applied_known: bool, periods: int = 2000) -> float:
    """Largest |command| of a command-source controller whose drive holds 0 V for ``periods`` samples."""
    cfg = config("command")
    ctrl = PositionController(cfg, gain_for(cfg).kp)
    drive = DcDrive(cfg.drive, cfg.friction, cfg.control.dt_s)
    ref = sample(cfg.reference, cfg.friction.vs, cfg.control.dt_s).position
    worst = 0.0
    for k in range(periods):
        applied = drive.applied_voltage if applied_known else None
        out = ctrl.step(float(ref[k]), drive.theta, drive.omega, drive.current, applied=applied)
        worst = max(worst, abs(out.voltage))
        drive.step(0.0)
    return worst


def test_the_observer_winds_up_only_on_unapplied_commands() -> None:
    # Taking its own commands for applied, the observer integrates them against a drive at 0 V
    # (the failure this guards against); with the drive's report of 0 V there is nothing to integrate.
    assert blocked_commands(applied_known=False) > 10.0
    assert blocked_commands(applied_known=True) < 1.0


def test_resume_starts_the_filters_at_the_present_sample() -> None:
    cfg = config("measured")
    kp = gain_for(cfg).kp
    ctrl = PositionController(cfg, kp)
    for _ in range(50):
        ctrl.step(0.02, 0.0, 5.0, 1.0)
    ctrl.resume(0.01, 0.0, 0.0, 0.0, applied=0.0)
    out = ctrl.step(0.01, 0.0, 0.0, 0.0, applied=0.0)
    # C(z) restarted at the present P input (unity DC gain) and the Q filters at rest: u = Kp e.
    assert out.u_ctrl == pytest.approx(kp * 0.01, rel=1e-12)
    assert out.u_comp == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    ("text", "fault"),
    [
        ("stall@2.3:2.0", Fault("stall", 2.3, 2.0)),
        ("delay@1:0.5:0.02", Fault("delay", 1.0, 0.5, 0.02)),
        (" block@0:1 ", Fault("block", 0.0, 1.0)),
    ],
)
def test_parse_fault(text: str, fault: Fault) -> None:
    assert parse_fault(text) == fault
    assert parse_fault(fault.describe()) == fault


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("stall", "expected KIND@T:D"),
        ("stall@1", "expected KIND@T:D"),
        ("stall@a:1", "expected KIND@T:D"),
        ("freeze@1:1", "fault kind 'freeze' is not allowed"),
        ("stall@-1:1", "start_s = -1.0 is out of range"),
        ("stall@1:nan", "duration_s = nan is out of range"),
        ("delay@1:1", "a delay L > 0 s is needed"),
        ("stall@1:1:0.1", "a delay L > 0 s is needed"),
    ],
)
def test_parse_fault_refuses(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_fault(text)


def test_fault_plan_tabulates_sample_windows() -> None:
    plan = FaultPlan([Fault("stall", 0.002, 0.003), Fault("delay", 0.0, 0.002, 0.0025)], 10, 1e-3)
    assert plan.stalled.tolist() == [False, False, True, True, True, False, False, False, False, False]
    assert plan.delay.tolist()[:3] == [3, 3, 0]
    assert not plan.dropped.any()
    assert not plan.blocked.any()


def test_post_fault_metrics_without_faults_are_nan() -> None:
    result = simulate_faults(config("command", **{"reference.duration": 0.1}), [], TIMEOUT_S)
    assert all(math.isnan(v) for v in post_fault_metrics(result, []).values())
    assert np.all(result.signals["answered"] == 1.0)

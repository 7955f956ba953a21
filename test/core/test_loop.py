"""The whole-loop linear check (core/loop.py): agreement with the no-load margins, with the engine, and the guard."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dc_servo_friction.core.engine import gain_for, simulate
from dc_servo_friction.core.loop import check_loop, loop_matrices
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schedule import margins
from dc_servo_friction.core.schema import ConfigError


@pytest.mark.parametrize("rate_hz", [500.0, 1000.0, 4000.0])
def test_whole_loop_without_compensation_has_the_no_load_margins(rate_hz: float) -> None:
    """Mode none: the loop broken at the command is Kp C P z^-1, so its margins are schedule.margins'."""
    cfg = Config.from_values({"compensation.mode": "none", "control.rate_hz": rate_hz})
    kp = 8.0
    ref = margins(kp, cfg.nominal_drive, cfg.control)
    got = check_loop(cfg, kp, math.nan).case("nominal")
    assert got is not None
    assert_allclose(got.gain_margin_db, ref.gain_margin_db, rtol=1e-6)
    assert_allclose(got.phase_margin_deg, ref.phase_margin_deg, atol=0.05)
    assert_allclose(got.max_pole_radius, ref.max_pole_radius, rtol=1e-9)


def _grows(values: dict[str, object], duration_s: float = 1.0) -> bool:
    """True if the engine's voltage grows from the first to the last tenth of a reference-free run."""
    cfg = Config.from_values({**values, "reference.name": "steps", "reference.duration": duration_s})
    u = simulate(cfg).signals["voltage"]
    n = u.size // 10
    return bool(np.max(np.abs(u[-n:])) > 10.0 * np.max(np.abs(u[:n])) + 1e-9)


@pytest.mark.parametrize(
    ("values", "stable"),
    [
        ({"control.rate_hz": 500.0, "compensation.tau_q": 5.0e-4, "friction.enabled": False}, False),
        ({"control.rate_hz": 500.0, "compensation.tau_q": 2.0e-3, "friction.enabled": False}, True),
        (
            {
                "control.rate_hz": 1000.0,
                "compensation.tau_q": 2.5e-4,
                "compensation.lead_factor": 0.0,
                "control.wc_ratio": 3.0,
                "friction.enabled": False,
            },
            True,
        ),
        (
            {
                "control.rate_hz": 1000.0,
                "compensation.tau_q": 5.0e-4,
                "compensation.lead_factor": 1.0,
                "friction.enabled": False,
            },
            False,
        ),
        (
            {
                "control.rate_hz": 1000.0,
                "compensation.tau_q": 2.0e-3,
                "compensation.lead_factor": 1.0,
                "friction.enabled": False,
            },
            True,
        ),
    ],
)
def test_pole_radius_predicts_whether_the_engine_loop_diverges(values: dict[str, object], stable: bool) -> None:
    """A stable linear loop (pole radius < 1) does not grow in the engine (friction off); an unstable one is refused."""
    cfg = Config.from_values({**values, "control.stability_policy": "clamp"})
    kp = 9.0
    a, b, c = loop_matrices(
        cfg.drive, (0.0, 0.0), cfg.nominal_drive, cfg.control, cfg.compensation, kp=kp, tau_q=cfg.compensation.tau_q
    )
    radius = float(np.max(np.abs(np.linalg.eigvals(a + b @ c))))
    assert (radius < 1.0) == stable
    engine = {**values, "control.Kp_schedule": "fixed", "control.Kp": kp, "control.min_gain_margin_db": 0.0}
    engine.update(
        {"control.min_phase_margin_deg": 0.0, "control.plant_error": 0.0, "control.family_min_gain_margin_db": 0.0}
    )
    if stable:
        assert not _grows(engine)
    else:
        # The engine never runs this loop: the guard refuses it (or clamps it to a slower filter).
        with pytest.raises(ConfigError, match="whole-loop check"):
            gain_for(Config.from_values({**engine, "control.stability_policy": "refuse"}))


def test_guard_clamps_the_500_hz_observer_to_a_stable_slower_filter() -> None:
    cfg = Config.from_values({"control.rate_hz": 500.0, "friction.enabled": False})
    d = gain_for(cfg)
    assert d.tau_q > cfg.compensation.tau_q
    assert d.loop is not None and d.loop.ok
    assert "whole-loop guard" in d.guard_note
    assert all(c.stable for c in d.loop.cases)


def test_guard_refuses_a_failing_loop_with_the_reason() -> None:
    cfg = Config.from_values({"control.rate_hz": 500.0, "control.Kp_xd": 0.05, "control.stability_policy": "refuse"})
    with pytest.raises(ConfigError, match=r"fails the whole-loop check: .* pole radius"):
        gain_for(cfg)


def test_presliding_regime_flags_the_fast_observer_that_rings_at_sqrt_sigma0_over_j() -> None:
    """Paper's eq. 10 at 1 kHz, tau_q = 0.35 ms: the free loop is stable, the bristle spring makes it unstable."""
    cfg = Config.from_values({"compensation.lead_factor": 0.0, "control.wc_ratio": 3.0})
    chk = check_loop(cfg, 11.0, 3.5e-4)
    free, pre = chk.case("nominal"), chk.case("nominal", "presliding")
    assert free is not None and pre is not None
    assert free.stable and not pre.stable
    assert not chk.ok


def test_lead_restarts_without_a_kick_after_a_resume() -> None:
    """After a gap the first estimate has no last step: u_comp is the plain estimate, then the lead acts again."""
    from dc_servo_friction.core.controller import PositionController

    cfg = Config.from_values({"compensation.lead_factor": 1.0, "compensation.tau_q": 2.0e-3})
    plain = Config.from_values({"compensation.lead_factor": 0.0, "compensation.tau_q": 2.0e-3})
    led, ref = PositionController(cfg, 10.0), PositionController(plain, 10.0)
    for c in (led, ref):
        c.resume(0.0, 0.0, 0.01, 0.3, applied=0.5)
    first = [c.step(0.0, 0.0, 0.01, 0.3, applied=0.5).u_comp for c in (led, ref)]
    assert first[0] == first[1]
    second = [c.step(0.0, 0.0, 0.02, 0.1, applied=0.5).u_comp for c in (led, ref)]
    assert second[0] != second[1]


@pytest.mark.parametrize(("tau_q", "stable"), [(1.0e-3, False), (2.2e-3, True)])
def test_presliding_regime_decides_where_the_led_observer_chatters(tau_q: float, stable: bool) -> None:
    """Default lead at 1 kHz: tau_q = 1 ms is unstable in presliding and chatters by volts; 2.2 ms is clean."""
    values = {"compensation.tau_q": tau_q, "control.stability_policy": "clamp", "control.Kp_schedule": "fixed"}
    values.update({"control.Kp": 18.0, "control.min_gain_margin_db": 0.0, "control.min_phase_margin_deg": 0.0})
    values.update({"control.plant_error": 0.0, "control.family_min_gain_margin_db": 0.0, "reference.amplitude": 1e-4})
    cfg = Config.from_values(values)
    pre = check_loop(cfg, 18.0, tau_q).case("nominal", "presliding")
    assert pre is not None and pre.stable == stable
    from dc_servo_friction.analysis.metrics import compute

    m = compute(simulate(cfg).signals, cfg.analysis.stuck_velocity)
    assert m.chattering != stable

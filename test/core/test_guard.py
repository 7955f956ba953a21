"""The whole-loop guard (core/guard.py): clamp never raises, and what it chose reaches both engine paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dc_servo_friction.core.controller import PositionController
from dc_servo_friction.core.engine import gain_for, simulate
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import ConfigError

#: A controller model so wrong (J x 0.2, eq. 9 on the measured current) that no slower Q filter and
#: no lower Kp keep the loop stable at the configured compensation gain.
#: Paper's eq. 10 (no lead, omega_c = 3 omega_N) from tau_q = 0.5 ms.
HOPELESS = {
    "nominal.J_factor": 0.2,
    "compensation.u_hat_source": "measured",
    "reference.duration": 1.0,
    "compensation.tau_q": 5.0e-4,
    "compensation.lead_factor": 0.0,
    "control.wc_ratio": 3.0,
}


def test_clamp_lowers_the_compensation_gain_as_a_last_resort_and_says_so() -> None:
    cfg = Config.from_values(HOPELESS)
    d = gain_for(cfg)
    assert 0.0 <= d.comp_gain < cfg.compensation.gain
    assert "compensation gain lowered" in d.guard_note
    assert d.loop is not None
    stable = [c.stable for c in d.loop.cases if c.plant in ("nominal", "true")]
    assert stable and all(stable)
    assert PositionController.guarded(cfg, d).comp_gain == d.comp_gain


def test_refuse_raises_where_clamp_lowers_the_gain() -> None:
    with pytest.raises(ConfigError, match=r"control\.stability_policy = refuse"):
        gain_for(Config.from_values({**HOPELESS, "control.stability_policy": "refuse"}))


def test_the_guarded_compensation_gain_runs_identically_in_both_engine_paths() -> None:
    cfg = Config.from_values(HOPELESS)
    fast = simulate(cfg, backend="compiled")
    slow = simulate(cfg, backend="python")
    assert np.max(np.abs(fast.signals["theta"] - slow.signals["theta"])) <= 1e-12
    assert np.max(np.abs(fast.signals["u_comp"] - slow.signals["u_comp"])) <= 1e-9
    assert np.all(np.isfinite(slow.signals["voltage"]))


@pytest.mark.parametrize("rate_hz", [1000.0, 2000.0])
def test_the_default_keeps_its_compensation_gain(rate_hz: float) -> None:
    """A slower Q filter or a lower Kp suffice for the default: the compensation gain stays as configured."""
    d = gain_for(Config.from_values({"control.rate_hz": rate_hz}))
    assert math.isnan(d.comp_gain)
    assert "compensation gain lowered" not in d.guard_note
    assert d.loop is not None and d.loop.ok


def test_a_gain_choice_that_gives_the_same_gain_reuses_the_guards_choice() -> None:
    """A live set of control.Kp_xd whose gain stays clamped costs no new check or search; the policy still counts."""
    a = gain_for(Config.from_values({"control.Kp_xd": 1.0}))
    b = gain_for(Config.from_values({"control.Kp_xd": 0.6}))
    assert a.clamped and b.clamped and a.requested != b.requested
    assert (a.kp, a.tau_q, a.guard_note) == (b.kp, b.tau_q, b.guard_note)
    assert a.loop is b.loop  # the same cached check, not a second one
    with pytest.raises(ConfigError, match=r"control\.stability_policy = refuse"):
        gain_for(Config.from_values({**HOPELESS, "control.stability_policy": "refuse", "control.Kp_xd": 0.6}))

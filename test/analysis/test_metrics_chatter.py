"""Chatter metrics of :mod:`dc_servo_friction.analysis.metrics` on signals with known steps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dc_servo_friction.analysis.metrics import CHATTER_STEP_V, chatter, compute


def _signals(voltage: np.ndarray) -> dict[str, np.ndarray]:
    n = voltage.size
    zeros = np.zeros(n)
    return {"reference": zeros, "theta": zeros, "omega": zeros, "reference_velocity": zeros, "voltage": voltage}


def test_alternating_voltage_chatters_by_twice_its_amplitude() -> None:
    """An alternating u = +-a: every step is 2a, so the RMS step is 2a and every step counts."""
    a = 0.4
    u = a * (-1.0) ** np.arange(1001)
    m = compute(_signals(u), 1.0e-4)
    assert_allclose(m.voltage_chatter_v, 2.0 * a, rtol=1e-12)
    assert m.voltage_chatter_fraction == 1.0
    assert m.chattering


def test_smooth_ramp_has_its_slope_per_sample_as_chatter_and_no_large_steps() -> None:
    u = np.linspace(0.0, 1.0, 101)  # steps of 0.01 V
    m = compute(_signals(u), 1.0e-4)
    assert_allclose(m.voltage_chatter_v, 0.01, rtol=1e-9)
    assert m.voltage_chatter_fraction == 0.0
    assert not m.chattering


@pytest.mark.parametrize("step", [0.5 * CHATTER_STEP_V, 2.0 * CHATTER_STEP_V])
def test_chatter_fraction_counts_only_steps_above_the_threshold(step: float) -> None:
    u = np.zeros(200)
    u[50:] = step  # one step among 199
    rms, frac = chatter(u)
    assert_allclose(rms, step / math.sqrt(199.0), rtol=1e-12)
    assert frac == (1.0 / 199.0 if step > CHATTER_STEP_V else 0.0)


def test_chatter_skips_non_finite_steps_and_is_nan_without_steps() -> None:
    u = np.array([0.0, 0.1, math.nan, 0.3, 0.2])
    rms, _ = chatter(u)
    assert_allclose(rms, math.sqrt((0.1**2 + 0.1**2) / 2.0), rtol=1e-12)
    assert all(math.isnan(x) for x in chatter(np.array([1.0])))


def test_simulate_rows_carry_the_chatter_of_their_voltage() -> None:
    """A simulated run's row holds voltage_chatter_v equal to the RMS step of its recorded voltage."""
    from dc_servo_friction.core.engine import simulate
    from dc_servo_friction.core.params import Config
    from dc_servo_friction.sweep.row import result_row

    cfg = Config.from_values({"reference.periods": 0.25})
    result = simulate(cfg)
    row = result_row(result, "paper")
    rms, frac = chatter(result.signals["voltage"])
    assert row["voltage_chatter_v"] == rms
    assert row["voltage_chatter_fraction"] == frac
    assert 0.0 < rms < 1.0

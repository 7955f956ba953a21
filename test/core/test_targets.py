"""The default compensation against the targets it is designed for (offline engine, deterministic).

Every amplitude of ``scales`` at 1 kHz better than none and clean; the paper reference clean at every
rate, with the 2 kHz gain; 500 Hz without friction stable. The figures are BENCHMARKS.md's tables 1 and 8.
"""

from __future__ import annotations

import pytest

from dc_servo_friction.analysis.metrics import Metrics, compute
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import SCALES


def _pair(values: dict[str, object]) -> tuple[Metrics, Metrics]:
    """(none, default) metrics of one configuration."""
    out = []
    for mode in ("none", "inverse_model"):
        cfg = Config.from_values({**values, "compensation.mode": mode})
        out.append(compute(simulate(cfg).signals, cfg.analysis.stuck_velocity))
    return out[0], out[1]


#: The least gain vs none the default must reach at 1 kHz per amplitude [rad] (1.0: never worse than none).
FLOORS = {1.0e-4: 1.0, 1.0e-3: 5.0, 1.0e-2: 20.0, 1.0e-1: 1.0, 1.0: 1.0}


@pytest.mark.parametrize("amplitude", SCALES)
def test_default_beats_none_cleanly_at_every_scale(amplitude: float) -> None:
    none, comp = _pair({"reference.amplitude": amplitude})
    assert none.rms_error_rad / comp.rms_error_rad >= FLOORS[amplitude]
    assert not comp.chattering


def test_default_at_2_khz_gains_30x_cleanly() -> None:
    none, comp = _pair({"control.rate_hz": 2000.0})
    assert none.rms_error_rad / comp.rms_error_rad >= 30.0
    assert not comp.chattering


def test_default_at_500_hz_without_friction_is_stable() -> None:
    """Without friction there is nothing to compensate: the loop must merely stay as good as none."""
    none, comp = _pair({"control.rate_hz": 500.0, "friction.enabled": False})
    assert comp.rms_error_rad <= 2.0 * none.rms_error_rad
    assert comp.saturated_fraction == 0.0
    assert not comp.chattering

"""The degradation rules of a real-time loop: in-time window and its levels."""

from __future__ import annotations

import pytest

from dc_servo_friction.core.degrade import IN_TIME_OK, IN_TIME_WARN, InTimeWindow, level_for


@pytest.mark.parametrize(
    ("fraction", "level"),
    [(1.0, 0), (IN_TIME_OK, 0), (IN_TIME_OK - 1e-9, 1), (IN_TIME_WARN, 1), (IN_TIME_WARN - 1e-9, 2), (0.0, 2)],
)
def test_level_rises_by_thresholds_on_the_in_time_fraction(fraction: float, level: int) -> None:
    assert level_for(fraction) == level


def test_in_time_window_counts_only_the_last_n_periods() -> None:
    w = InTimeWindow(4)
    assert w.fraction == 1.0
    for v in (False, False, True, True):
        w.add(v)
    assert w.fraction == 0.5
    w.add(True)
    w.add(True)  # the two misses fell out of the window
    assert w.fraction == 1.0
    w.add(False)
    assert w.fraction == 0.75
    with pytest.raises(ValueError, match="n = 0"):
        InTimeWindow(0)

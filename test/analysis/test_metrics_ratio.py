"""The one improvement ratio against the `none` run, and its users (analyze report, simulate table)."""

from __future__ import annotations

import math

import pytest

from dc_servo_friction.analysis.metrics import ratio_vs_none


@pytest.mark.parametrize(
    ("none_error", "error", "want"),
    [
        (2.0e-3, 1.0e-3, 2.0),
        (1.0e-3, 4.0e-3, 0.25),
        (3.0e-4, 3.0e-4, 1.0),
        (1.0e-3, 0.0, math.nan),  # a perfect run has no finite ratio
        (1.0e-3, -1.0, math.nan),
        (math.nan, 1.0e-3, math.nan),
    ],
)
def test_ratio_is_none_error_over_this_error(none_error: float, error: float, want: float) -> None:
    got = ratio_vs_none(none_error, error)
    if math.isnan(want):
        assert math.isnan(got)
    else:
        assert got == pytest.approx(want, rel=1e-15)

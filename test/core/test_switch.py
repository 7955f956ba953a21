"""The sample from which a live parameter change applies (dc_servo_friction.core.switch)."""

from __future__ import annotations

import pytest

from dc_servo_friction.core.switch import SWITCH_LEAD_S, SWITCH_MARGIN, first_sample_after, switch_sample
from dc_servo_friction.core.timing import stamp_ns

MS = 1_000_000


@pytest.mark.parametrize("dt_s", [1e-3, 2.5e-4, 1.0 / 3000.0, 2e-3])
def test_the_first_sample_after_a_time_is_the_first_stamp_beyond_it(dt_s: float) -> None:
    for t in [-5, 0, 1, stamp_ns(7, dt_s) - 1, stamp_ns(7, dt_s), stamp_ns(7, dt_s) + 1, stamp_ns(123456, dt_s)]:
        k = first_sample_after(t, dt_s)
        assert stamp_ns(k, dt_s) > t
        assert k == 0 or stamp_ns(k - 1, dt_s) <= t


def test_a_change_applies_margin_periods_after_its_time() -> None:
    # At 1 kHz, a change at 10.4 ms applies from the first sample after 12.4 ms: sample 13.
    assert SWITCH_MARGIN == 2
    assert switch_sample(10 * MS + 400_000, 10, 1e-3) == 13
    assert switch_sample(10 * MS, 10, 1e-3) == 13  # exactly on a sample instant: the one after


def test_a_change_never_applies_to_a_sample_already_taken() -> None:
    assert switch_sample(10 * MS, 20, 1e-3) == 21  # its time lies in the past: the next sample
    assert switch_sample(None, 20, 1e-3) == 21  # unknown time: the next sample
    assert switch_sample(10 * MS, -1, 1e-3) == 13  # nothing taken yet


def test_a_change_on_another_clock_applies_from_the_next_sample() -> None:
    # A wall-clock time against lock-step sample times (a node without use_sim_time): far ahead.
    assert switch_sample(1_797_000_000 * 10**9, 500, 1e-3) == 501
    assert switch_sample(stamp_ns(500 + 1000 - SWITCH_MARGIN, 1e-3), 500, 1e-3) == 1501  # one second: still taken
    assert switch_sample(stamp_ns(500 + 1001 - SWITCH_MARGIN, 1e-3), 500, 1e-3) == 501


def test_two_readings_microseconds_apart_give_samples_at_most_one_apart() -> None:
    """The controller's own clock, read a little after its event's stamp: at most one sample later."""
    for t in range(0, 5 * MS, 997):
        a, b = switch_sample(t, 0, 1e-3), switch_sample(t + 20_000, 0, 1e-3)
        assert 0 <= b - a <= 1


def test_a_change_that_needs_a_whole_loop_check_applies_switch_lead_later() -> None:
    lead = round(SWITCH_LEAD_S / 1e-3)
    assert switch_sample(10 * MS + 400_000, 10, 1e-3, checked=True) == 11 + lead
    assert switch_sample(10 * MS, 10, 1e-3, checked=True) == 11 + lead  # exactly on a sample instant: after
    assert switch_sample(10 * MS, 2000, 1e-3, checked=True) == 2001  # in the past: the next sample
    one_second = stamp_ns(500 + 1000 - SWITCH_MARGIN, 1e-3)  # a second beyond the lead: still taken
    assert switch_sample(one_second, 500, 1e-3, checked=True) == 1501 + lead - SWITCH_MARGIN
    assert switch_sample(one_second + MS, 500, 1e-3, checked=True) == 501  # another clock

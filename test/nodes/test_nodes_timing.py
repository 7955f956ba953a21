"""The nodes' timing rules (core/timing.py, no ROS): hold, deadline misses, safe state, schedule, stamp gate."""

from __future__ import annotations

import math

import pytest

from dc_servo_friction.core.timing import (
    CommandLatch,
    Gate,
    Schedule,
    StampGate,
    Stats,
    Verdict,
    is_sample_stamp,
    sample_of,
    stamp_ns,
)

DT = 1e-3


def test_latch_applies_the_command_answering_the_previous_sample() -> None:
    latch = CommandLatch(DT, timeout_s=0.005)
    assert latch.latch(0) == (0.0, Verdict.START)  # engine: u_-1 = 0
    assert latch.offer(0, 1.5)
    assert latch.latch(1) == (1.5, Verdict.IN_TIME)


def test_late_command_is_held_then_safe_state_after_the_timeout() -> None:
    latch = CommandLatch(DT, timeout_s=0.005)
    latch.offer(9, 2.0)
    assert latch.latch(10) == (2.0, Verdict.IN_TIME)
    assert latch.latch(11) == (2.0, Verdict.LATE)  # the command answering 10 is missing: hold
    assert latch.latch(15) == (2.0, Verdict.LATE)  # answering 14 due; newest answers 9: 5 ms old
    assert latch.latch(16) == (0.0, Verdict.SAFE)  # 6 ms > 5 ms: 0 V
    latch.offer(15, -1.0)
    assert latch.latch(16) == (-1.0, Verdict.IN_TIME)  # fresh commands end the safe state


def test_latch_refuses_old_and_duplicate_commands_and_blocks_on_two_publishers() -> None:
    latch = CommandLatch(DT, timeout_s=0.05)
    assert latch.offer(5, 1.0)
    assert not latch.offer(5, 9.0)
    assert not latch.offer(3, 9.0)
    assert latch.latch(6, blocked=True) == (0.0, Verdict.BLOCKED)


def test_schedule_is_absolute_and_skips_whole_missed_periods() -> None:
    s = Schedule(t0_ns=1_000_000_000, dt_s=DT)
    assert s.deadline(1000) == 2_000_000_000  # t0 + k dt: no accumulated drift
    assert s.overdue(10, s.deadline(10) + 999_999) == 0
    assert s.overdue(10, s.deadline(10) + 3_200_000) == 3


def test_stamps_name_samples_exactly() -> None:
    assert stamp_ns(1234, DT) == 1_234_000_000
    assert sample_of(stamp_ns(987654, DT), DT) == 987654
    assert is_sample_stamp(5_000_000, DT) and not is_sample_stamp(5_400_000, DT) and not is_sample_stamp(-1, DT)
    assert sample_of(stamp_ns(3, 1 / 3000), 1 / 3000) == 3


def test_stamp_gate_past_future_restart_and_resync() -> None:
    g = StampGate(DT, tolerance_s=1.0)
    assert g.check(stamp_ns(500, DT)) is Gate.OK
    assert g.check(stamp_ns(500, DT)) is Gate.DUPLICATE  # the same sample again: not an error (lock-step re-offers)
    assert g.check(stamp_ns(400, DT)) is Gate.PAST
    assert g.check(stamp_ns(5000, DT)) is Gate.FUTURE
    assert g.check(stamp_ns(501, DT)) is Gate.OK
    assert g.check(stamp_ns(0, DT)) is Gate.RESTART  # back to the first samples: the publisher restarted
    assert g.check(stamp_ns(1, DT)) is Gate.OK
    results = [g.check(stamp_ns(10_000 + j, DT)) for j in range(5)]  # a real jump: accepted after 5 in a row
    assert results == [Gate.FUTURE] * 4 + [Gate.OK]


def test_stats_window_and_run_percentiles() -> None:
    s = Stats(capacity=1000)
    for v in range(1, 101):
        s.add(v * 1e-6)
    w = s.window()
    assert w["n"] == 100 and w["p50"] == pytest.approx(50.5e-6) and w["max"] == pytest.approx(100e-6)
    s.roll()
    assert math.isnan(s.window()["p50"])
    assert s.run()["n"] == 100 and s.run()["max"] == pytest.approx(100e-6)


def test_stats_memory_is_bounded_and_run_percentiles_cover_the_whole_run() -> None:
    """A long run keeps at most `capacity` values, sampled uniformly over the run (not the last ones)."""
    s = Stats(capacity=2000)
    n = 200_000
    for j in range(n):  # values rise linearly over the run: 0 .. 1
        s.add(j / n)
    r = s.run()
    assert r["n"] == n and r["max"] == pytest.approx((n - 1) / n)
    assert len(s._run) == 2000  # memory bound
    # A uniform sample of a linear ramp has median ~0.5 and p99 ~0.99; keeping only the newest values
    # (a ring buffer) would give a median near 0.995.
    assert r["p50"] == pytest.approx(0.5, abs=0.05)
    assert r["p99"] == pytest.approx(0.99, abs=0.01)

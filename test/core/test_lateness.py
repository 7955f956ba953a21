"""core.lateness.LateGuard: 0 V below timing.min_in_time over the last second, back at RESUME_MARGIN above it."""

from __future__ import annotations

from dc_servo_friction.core.lateness import MIN_FILL, RESUME_MARGIN, LateGuard
from dc_servo_friction.core.timing import InTimeWindow

N = 100


def _feed(guard: LateGuard, window: InTimeWindow, ticks: list[bool]) -> list[bool | None]:
    out = []
    for t in ticks:
        window.add(t)
        out.append(guard.update(window))
    return out


def test_it_degrades_below_the_threshold_and_resumes_only_at_the_margin_above() -> None:
    guard, window = LateGuard(0.9), InTimeWindow(N)
    assert _feed(guard, window, [True] * N) == [None] * N
    changes = _feed(guard, window, [False] * 11)
    assert changes[:10] == [None] * 10  # down to 90 % in time: not below
    assert changes[10] is True and guard.active  # 89 %
    fractions = []
    while guard.active:
        window.add(True)
        fractions.append(window.fraction)
        guard.update(window)
        assert len(fractions) < 10 * N
    assert fractions[-1] >= 0.9 + RESUME_MARGIN > fractions[-2], fractions[-3:]


def test_it_waits_for_a_tenth_of_the_window_and_zero_disables_it() -> None:
    guard, window = LateGuard(0.9), InTimeWindow(N)
    changes = _feed(guard, window, [False] * N)
    first = changes.index(True)
    assert first == round(MIN_FILL * N) - 1  # the first tick at which the window holds a tenth of its length
    off, window = LateGuard(0.0), InTimeWindow(N)
    assert _feed(off, window, [False] * N) == [None] * N
    assert not off.active


def test_its_lines_name_the_fraction_the_threshold_and_the_remedies() -> None:
    guard, window = LateGuard(0.9), InTimeWindow(N)
    _feed(guard, window, [False] * 20)
    line = guard.line(7, window, ("lock-step",))
    assert line.startswith("DEGRADED at sample 7: 0.0 % of the last second's commands in time")
    assert "timing.min_in_time = 0.9: 0 V until 95 %" in line
    assert line.endswith("try lock-step")
    _feed(guard, window, [True] * 500)
    assert not guard.active
    assert guard.line(9, window, ()).startswith("leaving the degraded state at sample 9: 100.0 %")


def test_the_latch_says_when_a_sample_is_answered() -> None:
    from dc_servo_friction.core.timing import CommandLatch

    latch = CommandLatch(0.001, 0.05)
    assert not latch.answered(0)
    assert latch.offer(0, 1.0)
    assert latch.answered(0) and not latch.answered(1)  # sample 0 counts (not falsy)
    assert latch.offer(3, 1.0)
    assert latch.answered(2) and latch.answered(3) and not latch.answered(4)

"""SourceGuard: a second answer for a sample marks two sources for the next HOLD_SAMPLES ticks."""

from __future__ import annotations

from dc_servo_friction.core.sources import HOLD_SAMPLES, SourceGuard
from dc_servo_friction.core.timing import CommandLatch


def test_no_second_answer_no_block() -> None:
    g = SourceGuard()
    assert not any(g.two_sources(t) for t in range(100))


def test_a_second_answer_blocks_the_next_two_ticks_then_lifts() -> None:
    g = SourceGuard()
    g.second_answer(published_k=10)  # arrived between tick 10 and tick 11
    assert [g.two_sources(t) for t in range(10, 15)] == [True, True, True, False, False]
    assert HOLD_SAMPLES == 2
    assert g.second_answers == 1
    g.reset()
    assert not g.two_sources(11)


def test_a_rogue_answering_every_sample_is_never_applied() -> None:
    # Drive ticks k = 1..n: the rogue's 24 V answer of sample k-1 arrives first, the controller's
    # after it, both before tick k; the drive blocks from the first duplicate on.
    latch, g = CommandLatch(1e-3, 0.05), SourceGuard()
    applied = []
    for k in range(1, 50):
        for u in (24.0, 0.5) if k > 10 else (0.5,):
            if not latch.offer(k - 1, u):
                g.second_answer(k - 1)
        u, _ = latch.latch(k, g.two_sources(k))
        applied.append(u)
    assert 24.0 not in applied
    assert applied[:10] == [0.5] * 10

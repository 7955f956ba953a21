"""nodes.host: the one scheduler of node loops (generators of waits), alone or composed, with a fake executor."""

from __future__ import annotations

from typing import Any

import pytest

pytest.importorskip("rclpy")

from dc_servo_friction.nodes.host import BATCH, ONCE, POLL, SLEEP, Steps, combine, run_loops


class FakeExecutor:
    """Records the waits carried out on it."""

    def __init__(self) -> None:
        """No wait yet."""
        self.calls: list[tuple[str, float]] = []

    def spin_once(self, timeout_sec: float) -> None:
        self.calls.append(("once", timeout_sec))

    def spin_until_future_complete(self, _future: Any, timeout_sec: float) -> None:
        self.calls.append(("batch", timeout_sec))


def test_one_loop_gets_its_own_waits_and_several_the_shortest_of_a_common_kind() -> None:
    assert combine([(BATCH, 0.01)]) == (BATCH, 0.01)
    assert combine([(SLEEP, 0.002), (SLEEP, 0.001)]) == (SLEEP, 0.001)
    assert combine([(BATCH, 0.01), (BATCH, 0.05)]) == (BATCH, 0.01)
    assert combine([(BATCH, 0.01), (SLEEP, 0.001), (ONCE, 0.1)]) == (ONCE, 0.001)
    assert combine([POLL, (BATCH, 0.05)]) == (ONCE, 0.0)


def test_loops_run_until_one_ends_and_the_others_are_closed_with_their_finally() -> None:
    log: list[str] = []

    def counted(name: str, n: int, wait: tuple[Any, float], code: int) -> Steps:
        try:
            for _ in range(n):
                yield wait
                log.append(name)
            return code
        finally:
            log.append(f"{name} closed")

    ex = FakeExecutor()
    code = run_loops(ex, [counted("drive", 100, (ONCE, 0.001), 0), counted("reference", 3, (BATCH, 0.01), 0)])
    assert code == 0
    # Every wait is the shortest (the drive's) and of kind ONCE; each loop is resumed after every wait.
    assert ex.calls == [("once", 0.001)] * 3
    assert log[:6] == ["drive", "reference"] * 3
    assert sorted(log[6:]) == ["drive closed", "reference closed"]


def test_the_code_is_the_first_non_zero_of_the_loops_that_ended() -> None:
    def ends(code: int, after: int) -> Steps:
        for _ in range(after):
            yield SLEEP, 0.0
        return code

    assert run_loops(FakeExecutor(), [ends(0, 2), ends(1, 2)]) == 1
    assert run_loops(FakeExecutor(), [ends(3, 0), ends(0, 5)]) == 3  # ended before its first wait
    assert run_loops(FakeExecutor(), [ends(0, 1)]) == 0

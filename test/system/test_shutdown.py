"""Stopping nodes one at a time (dc_servo_friction.system.stop): order, and SIGINT -> SIGTERM -> SIGKILL escalation."""

from __future__ import annotations

import signal

import pytest

from dc_servo_friction.system import stop as shutdown


class FakeProc:
    """Exits ``polls_to_exit`` polls after it receives one of the signals it ``obeys``."""

    def __init__(self, name: str, log: list[tuple[str, str]], obeys: tuple[int, ...], polls_to_exit: int = 3) -> None:
        """Record signals and the exit into ``log`` as (event, name)."""
        self.name = name
        self.log = log
        self.obeys = obeys
        self.polls_left: int | None = None
        self.polls_to_exit = polls_to_exit
        self.code: int | None = None

    def poll(self) -> int | None:
        if self.code is None and self.polls_left is not None:
            self.polls_left -= 1
            if self.polls_left <= 0:
                self.code = 0
                self.log.append(("exit", self.name))
        return self.code

    def send_signal(self, sig: int) -> None:
        assert self.code is None, f"{self.name} got a signal after its exit"
        self.log.append((signal.Signals(sig).name, self.name))
        if sig in self.obeys and self.polls_left is None:
            self.polls_left = self.polls_to_exit


@pytest.fixture(autouse=True)
def _fast(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutdown, "SETTLE_S", 0.0)


def test_each_node_is_signalled_only_after_the_previous_one_exited() -> None:
    log: list[tuple[str, str]] = []
    procs = [FakeProc(n, log, (signal.SIGINT,)) for n in ("drive", "controller", "recorder")]
    shutdown.stop_in_order(procs, grace_s=1.0)
    assert log == [
        ("SIGINT", "drive"),
        ("exit", "drive"),
        ("SIGINT", "controller"),
        ("exit", "controller"),
        ("SIGINT", "recorder"),
        ("exit", "recorder"),
    ]


def test_a_node_that_ignores_sigint_gets_sigterm_then_sigkill_and_the_next_waits() -> None:
    log: list[tuple[str, str]] = []
    stubborn = FakeProc("drive", log, (signal.SIGKILL,))
    term = FakeProc("controller", log, (signal.SIGTERM,))
    shutdown.stop_in_order([stubborn, term], grace_s=0.05, term_s=0.05, kill_s=1.0)
    assert log == [
        ("SIGINT", "drive"),
        ("SIGTERM", "drive"),
        ("SIGKILL", "drive"),
        ("exit", "drive"),
        ("SIGINT", "controller"),
        ("SIGTERM", "controller"),
        ("exit", "controller"),
    ]


def test_processes_that_already_exited_are_skipped() -> None:
    log: list[tuple[str, str]] = []
    gone = FakeProc("model", log, (signal.SIGINT,))
    gone.code = 3
    shutdown.stop_in_order([gone], grace_s=1.0)
    assert log == []

"""A live set's whole-loop check off the loop: which changes go there, and the thread that runs them (no rclpy)."""

from __future__ import annotations

import os
import sys
import threading

import pytest

from dc_servo_friction.core.engine import gain_for
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import ConfigError
from dc_servo_friction.nodes.offloop import SWITCH_INTERVAL_S, off_loop, plan_check, start_workers

BASE = Config.from_values({})


def _plan(values: dict[str, object], *, running: bool = True, lockstep: bool = False) -> tuple[bool, bool]:
    return plan_check(Config.from_values(values), BASE, running=running, lockstep=lockstep)


def test_only_a_change_of_the_decisions_inputs_needs_a_check() -> None:
    assert plan_check(BASE, BASE, running=True, lockstep=False) == (False, False)
    assert _plan({"timing.command_timeout": 0.02}) == (False, False)  # not an input of the gain decision
    assert plan_check(BASE, None, running=True, lockstep=False) == (True, True)  # nothing to compare with


def test_a_new_gain_or_loop_in_a_running_real_time_loop_is_checked_off_the_loop() -> None:
    assert _plan({"control.Kp_xd": 0.05}) == (True, True)  # a new gain below the margin limit
    assert _plan({"control.T_F": 1.5e-3}) == (True, True)  # a new loop


def test_any_change_of_the_loop_in_a_running_real_time_loop_is_prepared_off_the_loop() -> None:
    """Even without a new decision: the new controller costs a millisecond or two, time the loop does not have."""
    assert _plan({"control.Kp_xd": 0.5}) == (True, True)  # still clamped: the same decision inputs
    assert _plan({"control.Kp_xd": 0.5}, lockstep=True) == (False, False)  # lock-step: prepared in the set


def test_where_the_check_may_refuse_or_nothing_waits_it_stays_in_the_set() -> None:
    assert _plan({"control.T_F": 1.5e-3}, lockstep=True) == (True, False)
    assert _plan({"control.T_F": 1.5e-3}, running=False) == (True, False)
    assert _plan({"control.Kp_xd": 0.05, "control.stability_policy": "refuse"}) == (True, False)
    refuse = Config.from_values({"control.stability_policy": "refuse"})
    assert plan_check(refuse, BASE, running=True, lockstep=False) == (True, False)
    with pytest.raises(ConfigError, match="stability_policy = refuse"):  # the check in the set refuses the default
        gain_for(refuse)
    assert _plan({"drive.J": 1000.0}) == (True, False)  # no positive gain: refused in the set


def test_the_check_runs_in_a_thread_that_gives_way_and_hands_its_result_or_error_over() -> None:
    seen: dict[str, object] = {}
    release = threading.Event()

    def check() -> int:
        tid = threading.get_native_id()
        seen["thread"] = threading.current_thread() is not threading.main_thread()
        seen["policy"] = os.sched_getscheduler(tid)
        seen["nice"] = os.getpriority(os.PRIO_PROCESS, tid)
        seen["interval"] = sys.getswitchinterval()
        release.wait(10.0)
        return 42

    before = sys.getswitchinterval()
    future = off_loop(check)
    assert not future.done()
    release.set()
    assert future.result(timeout=10.0) == 42
    nice = os.getpriority(os.PRIO_PROCESS, 0)  # the process's: the thread keeps it
    interval = pytest.approx(SWITCH_INTERVAL_S)
    assert seen == {"thread": True, "policy": os.SCHED_OTHER, "nice": nice, "interval": interval}
    assert sys.getswitchinterval() == before

    def fails() -> int:
        msg = "no gain"
        raise ValueError(msg)

    failed = off_loop(fails)
    with pytest.raises(ValueError, match="no gain"):
        failed.result(timeout=10.0)
    assert sys.getswitchinterval() == before


def test_a_check_starts_no_thread_once_the_workers_run() -> None:
    """Starting a thread inside a set's callback held the loop for milliseconds: the workers run before any set."""
    start_workers()
    threads = threading.active_count()
    futures = [off_loop(lambda i=i: i) for i in range(5)]
    assert [f.result(timeout=10.0) for f in futures] == list(range(5))
    assert threading.active_count() == threads

"""A live set's preparation off the loop: which changes go there, and the process that runs them (no rclpy)."""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dc_servo_friction.core.engine import gain_for
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import ConfigError
from dc_servo_friction.nodes.offloop import off_loop, plan_check, start_workers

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


def _where() -> dict[str, int]:
    """Where a job runs: its process, scheduling policy and nice (a module-level function: it is pickled)."""
    return {"pid": os.getpid(), "policy": os.sched_getscheduler(0), "nice": os.getpriority(os.PRIO_PROCESS, 0)}


def _slow_value(value: str) -> str:
    time.sleep(0.01)
    return value


def _fails() -> int:
    msg = "no gain"
    raise ConfigError(msg)


def _in_a_fresh_process(test: str) -> None:
    """Run ``test`` (a function of this module) in a new interpreter, which has no thread but its main one."""
    code = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import test_offloop; test_offloop.{test}()"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180, check=False)
    assert done.returncode == 0, done.stderr[-3000:]


def worker_runs_jobs_under_ordinary_scheduling_and_hands_results_and_errors_over() -> None:
    assert start_workers()  # no thread but the main one: forked
    first, second = off_loop(_where).result(timeout=60.0), off_loop(_where).result(timeout=60.0)
    assert first["pid"] != os.getpid() and first["pid"] == second["pid"]  # one process, started once
    assert first["policy"] == os.SCHED_OTHER
    assert first["nice"] == os.getpriority(os.PRIO_PROCESS, 0)
    with pytest.raises(ConfigError, match="no gain"):
        off_loop(_fails).result(timeout=60.0)
    assert off_loop(sum, [1, 2, 3]).result(timeout=60.0) == 6  # arguments are handed over too
    jobs = [off_loop(sum, [i, 1]) for i in range(5)]  # in flight together, each gets its own result
    assert [j.result(timeout=60.0) for j in reversed(jobs)] == [5, 4, 3, 2, 1]
    # A job its node dropped (a newer set replaced the change) never hands its outcome to another.
    for _ in range(20):
        off_loop(_slow_value, "dropped")
        gc.collect()
        assert off_loop(_slow_value, "kept").result(timeout=60.0) == "kept"
    config = Config.from_values({"control.Kp_xd": 0.05, "compensation.mode": "model_following"})
    # By repr: NaN fields (no observer's tau_q, the configured gain) are equal there, exactly as floats print.
    assert repr(off_loop(gain_for, config).result(timeout=120.0)) == repr(gain_for(config))


def a_check_never_waits_behind_a_preparation() -> None:
    assert start_workers()
    preparing = off_loop(time.sleep, 30.0)  # a long preparation in the "prepare" lane
    checked = off_loop(_where, lane="check").result(timeout=60.0)  # a set's check, meanwhile
    assert not preparing.done()  # answered while the preparation still ran: a process of its own
    assert checked["pid"] != os.getpid()
    assert checked["policy"] == os.SCHED_OTHER


def worker_that_was_killed_fails_its_jobs_and_leaves_the_work_to_a_thread() -> None:
    assert start_workers()
    pid = off_loop(_where).result(timeout=60.0)["pid"]
    pending = off_loop(time.sleep, 30.0)  # in the worker when it dies
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(RuntimeError, match="worker died"):
        pending.result(timeout=60.0)
    assert off_loop(_where).result(timeout=60.0)["pid"] == os.getpid()  # a thread of this process now


def test_the_work_runs_in_a_worker_process_under_ordinary_scheduling_and_hands_its_result_or_error_over() -> None:
    """Not a thread: the check's numpy calls hold the interpreter's lock for milliseconds (nodes.offloop)."""
    _in_a_fresh_process("worker_runs_jobs_under_ordinary_scheduling_and_hands_results_and_errors_over")


def test_a_sets_check_runs_in_a_worker_of_its_own_beside_the_preparations() -> None:
    """So that a set's reply never waits for an earlier change's preparation (up to seconds)."""
    _in_a_fresh_process("a_check_never_waits_behind_a_preparation")


def test_a_killed_worker_fails_its_jobs_and_the_work_goes_on_in_a_thread() -> None:
    _in_a_fresh_process("worker_that_was_killed_fails_its_jobs_and_leaves_the_work_to_a_thread")


def test_with_threads_running_no_worker_is_forked_and_a_thread_does_the_work() -> None:
    """A node built by other code (its DDS threads run): no fork of a process with threads."""
    threading.Thread(target=time.sleep, args=(5.0,), daemon=True).start()
    assert not start_workers()
    assert off_loop(_where).result(timeout=60.0)["pid"] == os.getpid()
    with pytest.raises(ConfigError, match="no gain"):
        off_loop(_fails).result(timeout=60.0)


def test_the_models_loop_prepared_off_the_loop_goes_on_as_the_offline_no_load_loop() -> None:
    """A live change's replay of samples 0..k-1 runs in the worker; the model then computes from sample k on."""
    pytest.importorskip("rclpy")
    from dc_servo_friction.core.engine import simulate
    from dc_servo_friction.core.reference import reference_at, trajectory_of
    from dc_servo_friction.nodes.model import noload_at

    config = Config.from_values({"compensation.mode": "model_following", "reference.duration": 0.3})
    expected = simulate(config).signals["model_theta"]
    loop = off_loop(noload_at, config, 100).result(timeout=120.0)
    traj = trajectory_of(config)
    got = [loop.step(reference_at(traj, j)[0]).state.theta for j in range(100, 150)]
    assert max(abs(g - e) for g, e in zip(got, expected[100:150], strict=True)) <= 1e-12

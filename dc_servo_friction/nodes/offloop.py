"""A live set's whole-loop check, off the executor thread (no rclpy).

A live change of the loop keys needs the gain decision of the new loop (core.engine.gain_for: the
schedule, then the whole-loop guard), which costs milliseconds to seconds. Computed inside the set's
callback it would hold the executor, and with it the loop, for that long (the drive then goes to its
safe state). The controller and the model therefore run it here, in a thread of its own, while the
loop runs on with the old values; the change applies from its switch sample (core.switch), which lies
:data:`~dc_servo_friction.core.switch.SWITCH_LEAD_S` after the set, time the check has to finish.

The thread gives way to the loop: it runs under ordinary scheduling (SCHED_OTHER), whatever real-time
priority the node's threads have, so a real-time loop thread always runs before it; and while it runs
the interpreter hands the GIL over every :data:`SWITCH_INTERVAL_S` (instead of every 5 ms), so a
callback of the loop waits for it at most about that long. It keeps the process's nice value: at nice 19
it got so little CPU beside the other nodes of a loaded 2-core machine that its check missed the lead.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import TypeVar

from dc_servo_friction.core.engine import decision_inputs
from dc_servo_friction.core.params import Config

T = TypeVar("T")

#: How often [s] the interpreter hands the GIL over while a check runs (Python's default is 5 ms).
SWITCH_INTERVAL_S = 2e-4

_lock = threading.Lock()
_running = 0
_default_interval = sys.getswitchinterval()


def _give_way() -> None:
    """Ordinary scheduling for the calling thread only (on Linux a thread id names one thread)."""
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_OTHER, os.sched_param(0))


def _interval(delta: int) -> None:
    global _running  # noqa: PLW0603 - one process-wide count of running checks
    with _lock:
        _running += delta
        sys.setswitchinterval(SWITCH_INTERVAL_S if _running > 0 else _default_interval)


def off_loop(fn: Callable[[], T], name: str = "whole-loop check") -> Future[T]:
    """Run ``fn()`` in a daemon thread that gives way to the loop; its Future holds the result or the exception."""
    future: Future[T] = Future()

    def run() -> None:
        _give_way()
        _interval(+1)
        try:
            result = fn()
        except BaseException as exc:  # handed to whoever takes the result
            future.set_exception(exc)
        else:
            future.set_result(result)
        finally:
            _interval(-1)

    future.set_running_or_notify_cancel()
    threading.Thread(target=run, name=name, daemon=True).start()
    return future


def plan_check(config: Config, base: Config | None, *, running: bool, lockstep: bool) -> tuple[bool, bool]:
    """(checked, off) for a live change from ``base`` to ``config``, the same on the controller and the model.

    ``checked``: the gain decision's inputs change (core.engine.decision_inputs), so the change needs
    a whole-loop check and applies :data:`~dc_servo_friction.core.switch.SWITCH_LEAD_S` after the set.
    ``off``: that check runs off the loop: in a running real-time loop, under ``control.stability_policy
    = clamp`` (the guard then cannot refuse), with a positive scheduled gain (the one refusal left, made
    in the set). Otherwise it runs in the set's callback, and a failure refuses the set.

    Raises:
        ConfigError: The schedule refuses the gain.
    """
    inputs = decision_inputs(config)
    checked = base is None or inputs != decision_inputs(base)
    kp = inputs[1]
    clamp = config.control.stability_policy == "clamp"
    return checked, checked and running and not lockstep and clamp and kp > 0.0 and math.isfinite(kp)


def accepted_for(
    accepted: tuple[Config, bool, Future[T] | None] | None, config: Config
) -> tuple[bool, Future[T] | None]:
    """What a node's check_values accepted for ``config``: (it needs a check, the check off the loop or None).

    ``accepted`` is (config, it needs a check, the check or None) as check_values kept it; a different
    or no config gives (False, None).
    """
    if accepted is not None and accepted[0] == config:
        return accepted[1], accepted[2]
    return False, None

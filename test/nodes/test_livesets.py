"""A live set of a running real-time loop: its reply waits for sample boundaries, its check runs off the loop.

The controller runs in a process of its own (a script below), with its worker process and the
executor of ``ros2 run``, and a client in the same process sets its parameters through the services,
as ``ros2 param set`` does. The loop is simulated: the script calls the controller's sample boundary
(``at_slot``) where the loop would, after each command, and counts how often the node itself validated
values (``changed_values`` in the node's process).
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import pytest

pytest.importorskip("rclpy")

from dc_servo_friction.rosenv import private_domain_id, ros_env

_SCRIPT = r"""
import json, sys, time
from dc_servo_friction.nodes import offloop
worker = offloop.start_workers() if sys.argv[2] == "workers" else False
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
import dc_servo_friction.nodes.settable as settable
from dc_servo_friction.nodes.process import make_executor

rclpy.init(args=["x", "--ros-args", "-p", "timing.mode:=realtime", "-p", "control.rate_hz:=250.0"])
from dc_servo_friction.nodes.controller import ControllerNode

local = []
validate = settable.changed_values
def counted(*args, **kwargs):
    local.append(1)
    return validate(*args, **kwargs)
settable.changed_values = counted

ctrl = ControllerNode()
client_node = Node("probe")
executor = make_executor(sys.argv[1])
executor.add_node(ctrl)
executor.add_node(client_node)
client = AsyncParameterClient(client_node, "controller")
t0 = time.monotonic()
while not client.services_are_ready() and time.monotonic() - t0 < 30:
    executor.spin_once(timeout_sec=0.05)

def spin(seconds):
    until = time.monotonic() + seconds
    while time.monotonic() < until:
        executor.spin_once(timeout_sec=0.002)

def set_(name, value, slots=True):
    # One set, with a sample boundary every 4 ms (slots) or none (the loop stalled or not running).
    before, old = len(local), ctrl.values.get(name)
    future = client.set_parameters([Parameter(name, value=value)])
    held = False
    n = 0
    t0 = time.monotonic()
    while not future.done() and time.monotonic() - t0 < 20:
        spin(0.004)
        held = held or bool(ctrl.live_sets.queue)  # the call waits in the node's queue
        if slots:
            ctrl.at_slot()
            n += 1
        ctrl.live_sets.poll(time.monotonic_ns())  # as the node's loop does between its waits
    result = future.result().results[0]
    return {"ok": result.successful, "reason": result.reason, "held": held, "slots": n,
            "local_checks": len(local) - before, "value": ctrl.values.get(name), "old": old}

out = {"worker": worker, "idle": set_("control.Kp_xd", 0.07, slots=False)}
out["idle_undeclared"] = set_("no.such", 1.0, slots=False)["reason"]  # rclpy's own answer
ctrl.stepped_k = 10  # the real-time loop runs from here on
ctrl.epoch_ns = ctrl.get_clock().now().nanoseconds
out["running"] = set_("control.Kp_xd", 0.06)
out["staged"] = ctrl._staged is not None
out["refused"] = set_("drive.J", 1000.0)
out["stalled"] = set_("control.Kp_xd", 0.065, slots=False)
# Several parameters on the non-atomic service (``ros2 param load``): each checked off the loop in turn.
before = len(local)
future = client.set_parameters(
    [Parameter("control.Kp_xd", value=0.058), Parameter("control.T_F", value=1.2e-3), Parameter("no.such", value=1.0)]
)
t0 = time.monotonic()
while not future.done() and time.monotonic() - t0 < 20:
    spin(0.004)
    ctrl.at_slot()
out["each"] = {"results": [[r.successful, r.reason] for r in future.result().results],
               "local_checks": len(local) - before,
               "values": [ctrl.values["control.Kp_xd"], ctrl.values["control.T_F"]]}
# A set whose check went stale: another change lands between the check and the set.
future = client.set_parameters([Parameter("control.Kp_xd", value=0.055)])
t0 = time.monotonic()
while not ctrl.live_sets.queue and time.monotonic() - t0 < 5:
    spin(0.002)
ctrl.at_slot()  # its check goes off the loop
before = len(local)
ctrl.set_parameters([Parameter("control.T_F", value=1.1e-3)])  # another set, at once (not a service call)
while not future.done() and time.monotonic() - t0 < 20:
    spin(0.004)
    ctrl.at_slot()
out["stale"] = {"ok": future.result().results[0].successful, "local_checks": len(local) - before,
                "values": [ctrl.values["control.Kp_xd"], ctrl.values["control.T_F"]]}
print(json.dumps(out))
executor.shutdown()
"""


def _run(executor: str, workers: str) -> dict[str, Any]:
    env = ros_env(domain_id=private_domain_id(), force_localhost=True)
    done = subprocess.run(
        [sys.executable, "-c", _SCRIPT, executor, workers], env=env, capture_output=True, text=True, timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return out


@pytest.mark.parametrize("executor", ["events", "waitset"])
def test_a_live_set_is_answered_at_sample_boundaries_and_checked_off_the_loop(executor: str) -> None:
    out = _run(executor, "workers")
    assert out["worker"] is True
    idle = out["idle"]  # before the loop runs: rclpy's own set, answered at once
    assert idle["ok"] and idle["held"] is False and idle["local_checks"] == 1 and idle["value"] == 0.07
    running = out["running"]  # held over at least two boundaries (check sent, check taken); validated off the loop
    assert running["ok"] and running["held"] is True and running["slots"] >= 2, running
    assert running["local_checks"] == 0 and running["value"] == 0.06, running
    assert out["staged"]  # and applied from its switch sample (core.switch), as before
    refused = out["refused"]  # refused with the reason of the check at start-up, also off the loop
    assert not refused["ok"] and "Kp" in refused["reason"] and refused["local_checks"] == 0, refused
    assert refused["value"] == refused["old"]
    stalled = out["stalled"]  # no boundary comes: the node's loop takes the set, a step each STALL_NS
    assert stalled["ok"] and stalled["held"] and stalled["value"] == 0.065 and stalled["local_checks"] == 0, stalled
    each = out["each"]  # as rclpy answers it: one result per parameter; an undeclared one refused by rclpy
    assert [ok for ok, _ in each["results"]] == [True, True, False], each
    assert each["results"][2][1] == out["idle_undeclared"] and "undeclared" in out["idle_undeclared"], each
    assert each["local_checks"] == 0 and each["values"] == [0.058, 1.2e-3], each
    stale = out["stale"]  # checked again from the new values, not applied with the old check's result
    assert stale["ok"] and stale["local_checks"] == 1 and stale["values"] == [0.055, 1.1e-3], stale


def test_a_set_that_fails_in_the_loop_is_answered_as_refused() -> None:
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically

    from dc_servo_friction.nodes.livesets import _refused

    each = _refused(SetParameters.Response(), 2, "the set failed: X")
    assert [(r.successful, r.reason) for r in each.results] == [(False, "the set failed: X")] * 2
    atomic = _refused(SetParametersAtomically.Response(), 2, "the set failed: Y")
    assert (atomic.result.successful, atomic.result.reason) == (False, "the set failed: Y")


def test_without_workers_a_live_set_is_checked_at_a_boundary_not_in_a_thread() -> None:
    """The drive's and the reference's processes have no workers: the check runs at the set's boundary."""
    out = _run("events", "none")
    assert out["worker"] is False
    running = out["running"]
    assert running["ok"] and running["held"] is True and running["local_checks"] == 1, running
    assert running["value"] == 0.06
    refused = out["refused"]
    assert not refused["ok"] and "Kp" in refused["reason"] and refused["value"] == refused["old"], refused

"""One owner for the loop keys the model shares with the controller (nodes.owner).

The model takes the controller's start values (here the controller starts with a filter constant the
model was not given), follows a live `ros2 param set` on the controller, and refuses a set of a shared
key on itself, naming the owner. A key of its own stays settable on the model. Neither node needs the
drive for this: both answer their parameter services while they wait for it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback, wait_until
from rclpy.parameter import Parameter

from dc_servo_friction.core.schema import defaults, owned_keys
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe


def _waits_after(log: str, event: str, condition: str) -> bool:
    """True if a "waiting for" line after the line saying ``event`` no longer names ``condition``."""
    _, found, rest = log.partition(event)
    return bool(found) and any("waiting for" in line and condition not in line for line in rest.splitlines())


def test_the_model_follows_the_controllers_loop_keys_and_refuses_them_itself(tmp_path: Path) -> None:
    from rclpy.parameter_client import AsyncParameterClient

    owner, shared = owned_keys("model") or ("", ())
    assert owner == "controller" and {"control.Kp_xd", "control.T_F", "drive.J"} <= set(shared)
    start_t_f = 1.5e-3
    assert defaults()["control.T_F"] != start_t_f
    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    probe = Probe(domain)
    try:
        mode = {"compensation.mode": "model_following", "timing.peer_log_period": 0.5}
        model = cluster.start("model", mode)
        ctrl = cluster.start("controller", {**mode, "control.T_F": start_t_f})
        clients = {name: AsyncParameterClient(probe.node, name) for name in ("model", "controller")}
        for name, client in clients.items():
            probe.wait_for(client.services_are_ready, 60.0, f"the {name}'s parameter services")

        def call(future: Any) -> Any:
            probe.wait_for(future.done, 10.0, "a parameter service reply")
            return future.result()

        def value(node: str, key: str) -> float:
            return float(call(clients[node].get_parameters([key])).values[0].double_value)

        def settles(node: str, key: str, expected: float, what: str) -> None:
            probe.wait_for(lambda: value(node, key) == expected, 20.0, what)

        settles("model", "control.T_F", start_t_f, "the model to take the controller's start value")
        # In model_following the model waits for those values; once taken, it waits for the rest only.
        wait_until(lambda: _waits_after(model.stderr, "start values", "loop parameters"), 20.0, "the model's wait")
        live = call(clients["controller"].set_parameters([Parameter("control.Kp_xd", value=0.5)])).results[0]
        assert live.successful, live.reason
        settles("model", "control.Kp_xd", 0.5, "the model to follow the live set")
        wait_until(lambda: "following /controller, a change: control.Kp_xd=0.5" in model.stderr, 10.0, "its log")
        mine = call(clients["model"].set_parameters([Parameter("control.Kp_xd", value=0.7)])).results[0]
        assert not mine.successful
        assert "owned by /controller" in mine.reason and "set it on /controller" in mine.reason, mine.reason
        assert value("model", "control.Kp_xd") == 0.5
        own = call(clients["model"].set_parameters([Parameter("timing.peer_log_period", value=0.7)])).results[0]
        assert own.successful, own.reason  # a key of its own
        codes = cluster.stop_all()
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(model.stderr, ctrl.stderr)

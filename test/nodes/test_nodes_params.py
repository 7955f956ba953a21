"""Node parameters: declared from the one schema, refused at start naming the parameter, changed atomically.

A runtime change is validated as a whole (rejected with the reason, nothing changed).
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback, wait_until
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from dc_servo_friction.core.schema import keys_for_node
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe


@pytest.mark.parametrize(
    ("exe", "args", "needle"),
    [
        ("drive", ["-p", "drive.R_A:=-1.0"], "drive.R_A"),
        ("controller", ["-p", "friction.Fs:=0.01"], "friction.Fs"),
        ("model", ["-p", "drive.R_a:=2.0"], "did you mean drive.R_A"),
        ("reference", ["-p", "timing.mode:=fast"], "timing.mode"),
    ],
)
def test_bad_parameter_refused_at_start_naming_it(tmp_path: Path, exe: str, args: list[str], needle: str) -> None:
    cluster = Cluster(fresh_domain(), tmp_path)
    node = cluster.start(exe, {}, ["--ros-args", *args])
    rc = node.proc.wait(timeout=30.0)
    assert rc == 2
    assert needle in node.stderr
    assert no_traceback(node.stderr, node.stdout)


def test_runtime_set_parameters_validated_as_a_whole(tmp_path: Path) -> None:
    from rclpy.parameter_client import AsyncParameterClient

    domain = fresh_domain()
    cluster = Cluster(domain, tmp_path)
    ctrl = cluster.start("controller", {"timing.peer_log_period": 0.5})
    probe = Probe(domain)
    try:
        client = AsyncParameterClient(probe.node, "controller")
        probe.wait_for(client.services_are_ready, 30.0, "the controller's parameter services")
        # Started alone, it says what it waits for (and does not crash).
        wait_until(lambda: "waiting for the drive" in ctrl.stderr, 10.0, "the controller's waiting message")

        def call(future: object) -> object:
            probe.wait_for(future.done, 10.0, "a parameter service reply")  # type: ignore[attr-defined]
            return future.result()  # type: ignore[attr-defined]

        described = call(client.describe_parameters(["drive.R_A", "control.rate_hz", "drive.substeps"]))
        r_a, rate, substeps = described.descriptors
        assert "[ohm]" in r_a.description and r_a.floating_point_range
        assert rate.read_only and substeps.integer_range[0].from_value == 1
        names = call(client.list_parameters([], 0)).result.names
        assert set(names) - {"use_sim_time", "start_type_description_service"} == set(keys_for_node("controller"))

        def set_(*params: Parameter) -> object:
            return call(client.set_parameters_atomically(list(params))).result

        bad = set_(Parameter("drive.R_A", value=-1.0))
        assert not bad.successful and "drive.R_A" in bad.reason
        cross = set_(Parameter("friction.Fs", value=0.01))  # below Fc = 0.02: a cross-field rule of the core
        assert not cross.successful and "friction.Fs" in cross.reason
        both = set_(Parameter("control.T_F", value=0.002), Parameter("drive.J", value=0.0))
        assert not both.successful and "drive.J" in both.reason
        ro = set_(Parameter("control.rate_hz", value=500.0))
        assert not ro.successful
        values = call(client.get_parameters(["drive.R_A", "friction.Fs", "control.T_F", "control.rate_hz"])).values
        assert [v.double_value for v in values] == [2.0, 0.03, 1.0e-3, 1000.0]  # nothing half-applied
        good = set_(Parameter("control.T_F", value=0.002))
        assert good.successful
        got = call(client.get_parameters(["control.T_F"])).values[0]
        assert got.type == ParameterType.PARAMETER_DOUBLE and got.double_value == 0.002
        wait_until(lambda: "controller rebuilt" in ctrl.stderr, 10.0, "the controller to apply the change")
        # A gain schedule change whose gain stays clamped to the margin limit keeps the running controller.
        assert set_(Parameter("control.Kp_xd", value=0.5)).successful
        wait_until(lambda: "gain unchanged, controller state kept" in ctrl.stderr, 10.0, "the unchanged gain")
        assert ctrl.stderr.count("controller rebuilt") == 1, ctrl.stderr[-2000:]
        rc = ctrl.stop()
    finally:
        cluster.stop_all()  # first: a probe destroyed while its peers leave can livelock
        probe.close()
    assert rc == 0
    assert no_traceback(ctrl.stderr)

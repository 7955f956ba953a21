"""The composed layout: the four loop nodes in one process (the container ``servo``), the recorder in its own.

* ``dc-servo run --layout composed`` in lock-step equals the offline engine to 1e-9 rad, in both readings of
  the compensation, with five nodes in the graph and two processes.
* In real time every sample is in the bag, but those of a stall longer than nodes.drive.LATE_PUBLISH_MAX
  periods (the drive counts them: unpublished_periods), and every hosted node reports, naming the nodes it
  shares its process (and so its CPU figures) with.
* By hand, as ``ros2 run dc_servo_friction servo`` and ``... recorder`` with the shipped params file, the
  lock-step run equals offline too.
* ``servo --nodes`` refuses the recorder, unknown and repeated names with one line and exit 2.
"""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from nodes_support import Cluster, next_drive_misses, no_traceback, ros_args, wait_until

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.contract import DRIVE_STARTED, PROCESS_NODES_KEY, timing_reports_in
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.names import COMPOSABLE_NODES, CONTAINER_NAME, NODE_NAMES
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import load_config_file
from dc_servo_friction.nodes.servo import parse_nodes
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.rosenv import ros_env
from dc_servo_friction.system import ServoSystem
from dc_servo_friction.system.plan import node_command

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "dc_servo.yaml"


def _equals_offline(bag: Path, values: dict[str, object]) -> None:
    expected = simulate(Config.from_values(values)).signals
    run = read_bag(bag)
    n = len(expected["theta"])
    assert run.signals["theta"].size >= n
    assert np.max(np.abs(run.signals["theta"][:n] - expected["theta"])) <= 1e-9
    np.testing.assert_allclose(run.signals["voltage"][:n], expected["voltage"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("mode", ["inverse_model", "model_following"])
def test_composed_lockstep_run_equals_offline(tmp_path: Path, mode: str) -> None:
    values: dict[str, object] = {"reference.duration": 0.5, "compensation.mode": mode}
    with ServoSystem(timing="lockstep", out=tmp_path, values=values, layout="composed") as system:
        assert sorted(system.processes) == sorted(["recorder", CONTAINER_NAME])
        assert system.processes[CONTAINER_NAME].nodes == COMPOSABLE_NODES
        probe = system.probe(name="graph_probe")
        wait_until(lambda: set(NODE_NAMES) <= set(probe.node.get_node_names()), 60.0, "five nodes in the graph")
        system.wait_done()
    assert system.codes == dict.fromkeys(system.plan.nodes, 0)
    assert no_traceback(*(p.stdout for p in system.processes.values()))
    assert system.bag is not None
    _equals_offline(system.bag, {**values, "timing.mode": "lockstep"})


def test_composed_realtime_run_keeps_every_sample_and_each_node_reports(tmp_path: Path) -> None:
    values: dict[str, object] = {"reference.duration": 2.0, "control.rate_hz": 250.0}
    with ServoSystem(timing="realtime", out=tmp_path, values=values, layout="composed") as system:
        system.wait_done()
    assert system.codes == dict.fromkeys(system.plan.nodes, 0)
    host = system.processes[CONTAINER_NAME]
    reports = timing_reports_in(host.stdout)
    assert sorted(reports) == sorted(COMPOSABLE_NODES)
    for name, report in reports.items():
        assert report[PROCESS_NODES_KEY] == " ".join(COMPOSABLE_NODES), name
        assert report["samples"] > 0, name
    unpublished = reports["drive"]["counters"]["unpublished_periods"]
    assert system.bag is not None
    run = read_bag(system.bag)
    n = 2 * 250 + 1
    stamps = np.round(run.signals["t"] * 250.0).astype(int)
    got = np.unique(stamps[(stamps >= 0) & (stamps < n)])
    assert got.size >= n - unpublished, f"{got.size} of {n} drive samples in the bag, {unpublished} unpublished"
    # Every hosted node's diagnostics reach the bag (the drive publishes them in a period's slack), each
    # naming the nodes whose process CPU it reports.
    shared = {d.name: d.values.get(PROCESS_NODES_KEY) for d in run.diagnostics}
    for name in COMPOSABLE_NODES:
        assert shared.get(f"/{name}") == " ".join(COMPOSABLE_NODES), (name, sorted(shared))
    rms = float(np.sqrt(np.nanmean(run.signals["error"][:n] ** 2)))
    offline = simulate(Config.from_values({**values, "timing.mode": "realtime"})).signals["error"]
    expected = float(np.sqrt(np.mean(offline**2)))
    assert rms <= 1.2 * expected, f"tracking RMS {rms:.3g} rad, {expected:.3g} offline: the loop does not control"


def test_a_live_gain_set_composed_switches_both_nodes_at_one_sample_and_never_stalls_the_loop(tmp_path: Path) -> None:
    """The default layout of `dc-servo run`: the set's callback shares the executor with the drive.

    Its deadline misses are printed, for the record (benchmarks/bench_params.py measures them).
    """
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    values: dict[str, object] = {
        "reference.duration": 60.0,
        "control.rate_hz": 250.0,
        "compensation.mode": "model_following",
        "timing.model_lead": 1,
    }
    loop_nodes = ("drive", "controller", "model", "reference")
    with ServoSystem(timing="realtime", out=tmp_path, values=values, layout="composed", nodes=loop_nodes) as system:
        host = system.processes[CONTAINER_NAME]
        probe = system.probe()
        probe.record("diagnostics", DiagnosticArray)
        client = AsyncParameterClient(probe.node, "controller")
        probe.wait_for(client.services_are_ready, 60.0, "the controller's parameter services")
        probe.wait_for(lambda: DRIVE_STARTED in host.stdout, 60.0, "the drive's loop")
        probe.spin_for(2.0)  # past the start, whose first samples may miss (the model's lead still to come)
        misses_before = next_drive_misses(probe)
        safe_before = host.stdout.count("SAFE STATE")
        future = client.set_parameters([Parameter("control.Kp_xd", value=0.02)])
        probe.wait_for(future.done, 10.0, "the set's reply")
        assert future.result().results[0].successful, future.result().results[0].reason
        switched = re.compile(r"controller\]: controller rebuilt from sample (\d+)")
        followed = re.compile(r"model\]: no-load loop with the new values from sample (\d+)")
        probe.wait_for(lambda: bool(switched.search(host.stdout) and followed.search(host.stdout)), 10.0, "both")
        k_ctrl, k_model = int(switched.findall(host.stdout)[-1]), int(followed.findall(host.stdout)[-1])
        probe.spin_for(0.5)  # past the switch
        misses = next_drive_misses(probe) - misses_before
        print(f"composed: the controller switched at {k_ctrl}, the model at {k_model}; {misses} deadline misses")
        assert abs(k_ctrl - k_model) <= 1, (k_ctrl, k_model)
        assert "applies late" not in host.stdout
        assert host.stdout.count("SAFE STATE") == safe_before, host.stdout[-3000:]  # the drive never waited


def test_servo_and_recorder_started_by_hand_from_the_shipped_file_equal_offline(tmp_path: Path) -> None:
    overrides: dict[str, object] = {"timing.mode": "lockstep", "reference.duration": 0.3}
    cluster = Cluster(fresh_domain(), tmp_path)
    bag = tmp_path / "bag"
    shipped = ["--params-file", str(SHIPPED)]
    try:
        cluster.start(CONTAINER_NAME, {}, extra=[*shipped, *ros_args(overrides)[1:]])
        time.sleep(1.5)  # by hand: seconds between the starts
        cluster.start("recorder", {}, extra=[*shipped, *ros_args({**overrides, "recorder.output": str(bag)})[1:]])
        host = cluster.procs[0]
        wait_until(lambda: host.poll() is not None, 180.0, "the container to end with the reference's last sample")
        assert host.returncode == 0, host.stderr[-3000:]
    finally:
        codes = cluster.stop_all()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    _equals_offline(bag, {**load_config_file(SHIPPED), **overrides})


@pytest.mark.parametrize(
    ("nodes", "said"),
    [
        ("drive,recorder", "recorder is not hosted"),
        ("drive,motor", "unknown motor"),
        ("drive,drive", "a node named twice"),
        ("", "none given"),
    ],
)
def test_servo_refuses_nodes_it_cannot_host(nodes: str, said: str) -> None:
    with pytest.raises(ValueError, match=said):
        parse_nodes(nodes)


def test_the_servo_executable_says_so_in_one_line_and_exits_2() -> None:
    env = ros_env(domain_id=fresh_domain(), force_localhost=True)
    cmd = [*node_command(CONTAINER_NAME), "--nodes", "drive,recorder", "--ros-args", "-p", "timing.mode:=lockstep"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().startswith(f"{CONTAINER_NAME}: error: --nodes"), done.stderr
    assert "recorder is not hosted" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_servo_hosts_nodes_in_its_own_order_whatever_the_order_given() -> None:
    assert parse_nodes("reference, drive,model") == ("drive", "model", "reference")
    assert parse_nodes("controller,drive,model,reference") == COMPOSABLE_NODES

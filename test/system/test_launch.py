"""The launch file: its plan (always tested) and a real ``ros2 launch`` run where ``launch_ros`` is importable."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from dc_servo_friction.core.names import COMPOSABLE_NODES, CONTAINER_NAME, NODE_NAMES
from dc_servo_friction.core.schema import ConfigError
from dc_servo_friction.launching import LAUNCH_ARGUMENTS, launch_plan

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "config" / "dc_servo.yaml"
#: What `ros2 launch PKG FILE args...` does, without ros2cli: include the file with the arguments and run.
LAUNCH_SCRIPT = """
import sys
from launch import LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
args = [tuple(a.split(":=", 1)) for a in sys.argv[2:]]
service = LaunchService(argv=sys.argv[2:])
source = PythonLaunchDescriptionSource(sys.argv[1])
service.include_launch_description(IncludeLaunchDescription(source, launch_arguments=args))
sys.exit(service.run())
"""


def test_a_composed_plan_hosts_the_loop_nodes_in_the_container_with_the_same_overrides() -> None:
    processes = {n.executable: n.parameters for n in launch_plan(SHIPPED, "lockstep", bag="out/b")}
    plan = launch_plan(SHIPPED, "lockstep", bag="out/b", layout="composed")
    assert [n.executable for n in plan] == ["recorder", CONTAINER_NAME]
    recorder, container = plan
    assert recorder.parameters == processes["recorder"]
    assert list(container.hosted) == list(COMPOSABLE_NODES)
    assert container.hosted == {name: processes[name] for name in COMPOSABLE_NODES}
    assert container.ends_run and not container.parameters
    assert container.arguments() == ["--nodes", ",".join(COMPOSABLE_NODES)]
    doc = container.params_document()
    assert doc["controller"]["ros__parameters"]["use_sim_time"] is True
    assert "use_sim_time" not in doc["drive"]["ros__parameters"]
    with pytest.raises(ConfigError, match="layout"):
        launch_plan(SHIPPED, layout="threads")


def test_plan_starts_four_nodes_without_a_bag_and_five_with_one() -> None:
    assert [n.executable for n in launch_plan(SHIPPED)] == [n for n in NODE_NAMES if n != "recorder"]
    plan = launch_plan(SHIPPED, bag="out/b", storage="sqlite3")
    assert [n.executable for n in plan] == list(NODE_NAMES)
    assert plan[-1].parameters == {"recorder.output": "out/b", "recorder.storage": "sqlite3"}
    assert [n.executable for n in plan if n.ends_run] == ["reference"]


def test_plan_gives_sim_time_to_every_node_but_the_clock_source_in_lockstep() -> None:
    plan = launch_plan(SHIPPED, timing="lockstep", compensation="model_following", bag="b")
    for entry in plan:
        assert entry.parameters["timing.mode"] == "lockstep"
        assert entry.parameters["compensation.mode"] == "model_following"
        assert entry.parameters.get("use_sim_time", False) is (entry.executable != "drive")
    assert all("use_sim_time" not in n.parameters for n in launch_plan(SHIPPED, timing="realtime"))


def test_plan_takes_lockstep_from_the_params_file_when_no_timing_argument_is_given(tmp_path: Path) -> None:
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"timing": {"mode": "lockstep"}}}}))
    plan = launch_plan(params)
    assert "timing.mode" not in plan[0].parameters
    assert all(n.parameters.get("use_sim_time", False) is (n.executable != "drive") for n in plan)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"timing": "fast"}, "timing.mode"),
        ({"compensation": "magic"}, "compensation.mode"),
        ({"storage": "zip"}, "storage"),
    ],
)
def test_plan_refuses_a_bad_argument_naming_it(kwargs: dict[str, str], fragment: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(fragment)):
        launch_plan(SHIPPED, **kwargs)


def test_launch_arguments_cover_mode_timing_namespace_and_params_file() -> None:
    assert {"timing", "compensation", "namespace", "params_file"} <= {a.name for a in LAUNCH_ARGUMENTS}


def _launch_importable() -> bool:
    return all(importlib.util.find_spec(m) is not None for m in ("launch", "launch_ros"))


@pytest.mark.skipif(not _launch_importable(), reason="the ROS 'launch'/'launch_ros' packages are not installed here")
@pytest.mark.parametrize(
    ("timing", "layout"), [("lockstep", "processes"), ("realtime", "processes"), ("realtime", "composed")]
)
def test_ros2_launch_runs_one_axis_to_the_end_and_every_node_exits_0(
    colcon_install, tmp_path: Path, timing: str, layout: str
) -> None:
    params = tmp_path / "run.yaml"
    doc = yaml.safe_load(SHIPPED.read_text())
    doc["/**"]["ros__parameters"]["reference"]["duration"] = 0.3
    params.write_text(yaml.safe_dump(doc))
    launch_file = colcon_install.prefix / "share" / "dc_servo_friction" / "launch" / "dc_servo.launch.py"
    env = dict(colcon_install.env)
    # The install first; then wherever this interpreter found launch and launch_ros (a ROS underlay).
    env["PYTHONPATH"] = os.pathsep.join([env.get("PYTHONPATH", ""), *sys.path])
    bag = tmp_path / "bag"
    args = [f"timing:={timing}", "namespace:=/axis7", f"params_file:={params}", f"bag:={bag}", f"layout:={layout}"]
    done = subprocess.run(
        [sys.executable, "-c", LAUNCH_SCRIPT, str(launch_file), *args],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-4000:]
    finished = re.findall(r"\[INFO\] \[(\w+)-\d+\]: process has finished cleanly", out)
    processes = NODE_NAMES if layout == "processes" else ("recorder", CONTAINER_NAME)
    assert sorted(finished) == sorted(processes), out[-4000:]
    assert "process has died" not in out, out[-4000:]
    assert "reference done" in out
    assert (bag / "metadata.yaml").is_file()

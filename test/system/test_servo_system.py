"""The public system library: the plan it writes, and the example test of docs/examples run as a user runs it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dc_servo_friction.core.schema import flatten, nest
from dc_servo_friction.system import ServoSystem, plan_nodes

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "test_servo_system.py"


def test_nest_undoes_flatten() -> None:
    flat = {"drive.R_A": 2.5, "timing.mode": "lockstep", "a.b.c": 1}
    assert nest(flat) == {"drive": {"R_A": 2.5}, "timing": {"mode": "lockstep"}, "a": {"b": {"c": 1}}}
    assert flatten(nest(flat)) == flat


def test_plan_of_a_subset_counts_its_drive_state_readers_and_orders_the_nodes(tmp_path: Path) -> None:
    plan = plan_nodes({}, "lockstep", nodes=["drive", "controller", "model"], extra_state_readers=1)
    assert plan.nodes == ("model", "controller", "drive")
    assert plan.per_node["drive"]["timing.drive_state_subscribers"] == 3
    assert plan.per_node["model"]["use_sim_time"] is True and "use_sim_time" not in plan.per_node["drive"]
    assert plan.bag is None and "timing.wait_subscribers" not in plan.values
    full = plan_nodes({}, "realtime", bag=tmp_path / "bag", rt_priority=20)
    assert full.nodes == ("recorder", "model", "controller", "reference", "drive")
    assert full.per_node["drive"]["timing.drive_state_subscribers"] == 4
    assert full.values["timing.wait_subscribers"] == 1
    assert full.per_node["recorder"]["timing.rt_priority"] == 19
    assert full.document()["recorder"]["ros__parameters"]["recorder"]["output"] == str(tmp_path / "bag")


@pytest.mark.parametrize(("nodes", "timing"), [(["drive", "pilot"], "lockstep"), ([], "lockstep"), (None, "sometimes")])
def test_plan_refuses_unknown_nodes_and_modes(nodes: list[str] | None, timing: str) -> None:
    with pytest.raises(ValueError, match="expected"):
        plan_nodes({}, timing, nodes=nodes)


def test_system_refuses_a_run_directory_with_a_bag(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    with pytest.raises(FileExistsError, match="a bag already exists"):
        ServoSystem(out=tmp_path)


def test_example_tests_pass_when_run_like_a_users_suite(tmp_path: Path) -> None:
    pytest.importorskip("rclpy")
    shutil.copy(EXAMPLE, tmp_path / EXAMPLE.name)  # outside this repository: no conftest, no ini file
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", EXAMPLE.name]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=400, check=False)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "2 passed" in done.stdout, done.stdout[-2000:]

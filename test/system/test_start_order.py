"""Lock-step started by hand, in any order: five executables from the shipped params file finish and equal offline.

Each node is started as a user would: ``<exe> --ros-args --params-file config/dc_servo.yaml -p
timing.mode:=lockstep ...``, one after the other with seconds between the starts, in several orders
(the controller last among them). Nothing counts subscribers: the drive waits for its peers by name
and re-offers an unanswered sample; every node ignores a sample it already has.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from nodes_support import Cluster, no_traceback, ros_args, wait_until

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import load_config_file
from dc_servo_friction.rosenv import private_domain_id as fresh_domain

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "dc_servo.yaml"
GAP_S = 1.5
ORDERS = [
    ("recorder", "reference", "model", "drive", "controller"),  # the controller last
    ("drive", "controller", "model", "reference", "recorder"),  # the recorder last
    ("controller", "drive", "recorder", "reference", "model"),  # the model last
]
OVERRIDES: dict[str, object] = {"timing.mode": "lockstep", "reference.duration": 0.3}


def _start(cluster: Cluster, exe: str, params: dict[str, object]) -> None:
    """``exe --ros-args --params-file <shipped> -p k:=v ...`` (the file first, as a user types it)."""
    cluster.start(exe, {}, extra=["--params-file", str(SHIPPED), *ros_args(params)[1:]])


@pytest.mark.parametrize("order", ORDERS, ids="-".join)
def test_lockstep_started_by_hand_in_any_order_equals_offline(tmp_path: Path, order: tuple[str, ...]) -> None:
    cluster = Cluster(fresh_domain(), tmp_path)
    bag = tmp_path / "bag"
    try:
        for i, exe in enumerate(order):
            if i:
                time.sleep(GAP_S)  # the scenario itself: seconds between the starts, as by hand
            _start(cluster, exe, {**OVERRIDES, "recorder.output": str(bag)} if exe == "recorder" else OVERRIDES)
        ref = next(p for p in cluster.procs if p.name == "reference")
        wait_until(lambda: ref.poll() is not None, 180.0, "the reference node to finish the run")
        assert ref.returncode == 0, ref.stderr[-3000:]
    finally:
        codes = cluster.stop_all()
    assert all(rc == 0 for rc in codes.values()), codes
    assert no_traceback(*(p.stderr for p in cluster.procs))
    config = Config.from_values({**load_config_file(SHIPPED), **OVERRIDES})
    expected = simulate(config).signals
    run = read_bag(bag)
    n = len(expected["theta"])
    assert run.signals["theta"].size >= n
    assert np.max(np.abs(run.signals["theta"][:n] - expected["theta"])) <= 1e-9
    np.testing.assert_allclose(run.signals["voltage"][:n], expected["voltage"], rtol=0, atol=1e-9)


def test_a_drive_without_its_peers_names_them_and_gives_up_after_start_timeout(tmp_path: Path) -> None:
    cluster = Cluster(fresh_domain(), tmp_path)
    try:
        _start(cluster, "drive", {**OVERRIDES, "timing.start_timeout": 3.0})
        drive = cluster.procs[0]
        wait_until(lambda: drive.poll() is not None, 90.0, "the drive to give up")
    finally:
        cluster.stop_all()
    assert drive.returncode == 1, drive.stderr[-2000:]
    lines = [ln for ln in drive.stderr.splitlines() if "cannot start" in ln]
    assert len(lines) == 1, drive.stderr[-2000:]
    assert re.search(r"timing\.start_timeout = 3 s", lines[0]), lines[0]
    for peer in ("controller", "model", "reference", "recorder"):
        assert peer in lines[0], lines[0]
    assert no_traceback(drive.stderr)

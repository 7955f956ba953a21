"""The plant stays finite: a drive whose state goes non-finite reports ERROR, never publishes it, and ends the run.

A constant external torque of 1e306 N*m is in range and finite, and the first periods are finite too;
within about 40 samples the state overflows. The drive keeps its last finite state, applies 0 V,
logs one PLANT FAULT line (diagnostics ERROR) and exits with contract.EXIT_PLANT_FAULT; `dc-servo run` stops the run
with that one line (no timeout, no log tail).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from dc_servo_friction.contract import PLANT_FAULT, timing_reports_in
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.rosenv import ros_env


@pytest.mark.parametrize(("layout", "process"), [("processes", "drive"), ("composed", "servo")])
def test_a_non_finite_plant_stops_the_run_with_one_line(tmp_path: Path, layout: str, process: str) -> None:
    domain = fresh_domain()
    env = ros_env(domain_id=domain, force_localhost=True)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "dc_servo_friction.cli.main", "run", "--duration", "5", "--no-recorder"]
    cmd += ["--out", str(out), "--quiet", "--timeout", "170", "--set", "drive.external_torque=1e306"]
    cmd += ["--layout", layout]
    # No probe on drive/state: in lock-step its subscription would count as one of the drive's peers.
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180.0, check=False)
    err = res.stderr
    assert res.returncode == 1, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1].startswith(f"dc-servo run: {PLANT_FAULT}: the plant state went non-finite over sample"), err
    assert "timeout" not in err
    assert "Traceback" not in err
    assert len(lines) == 2, err  # the start line and the plant fault
    log = (out / "logs" / f"{process}.log").read_text(encoding="utf-8")
    assert "[ERROR]" in log
    assert PLANT_FAULT in log
    # The drive stopped at the fault (its report at shutdown), a few dozen samples in.
    report = timing_reports_in(log).get("drive")
    assert report is not None
    assert report["samples"] < 100

"""`dc-servo run`: the five processes end to end, and a node that exits early fails the run by name."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import fresh_domain

from dc_servo_friction.rosenv import ros_env


def _dc_servo(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    env = ros_env(domain_id=fresh_domain(), force_localhost=True)
    cmd = [sys.executable, "-m", "dc_servo_friction.cli.main", "run", *args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, check=False)


def test_run_lockstep_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = _dc_servo("--duration", "0.3", "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "reference done" in res.stderr
    for node in ("drive", "controller", "model", "reference"):
        log = (out / "logs" / f"{node}.log").read_text()
        assert "Traceback" not in log
    assert (out / "params.yaml").is_file()
    if (out / "logs" / "recorder.log").exists():
        assert (out / "bag").exists()
        assert "tracking error" in res.stdout, res.stdout


def test_run_reports_a_node_that_exits_early(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = _dc_servo(
        "--duration",
        "5",
        "--out",
        str(out),
        "--quiet",
        "--node-arg",
        "controller=-p",
        "--node-arg",
        "controller=drive.R_A:=-1.0",
    )
    assert res.returncode == 1, res.stderr
    assert "node controller exited early with code 2" in res.stderr
    assert "drive.R_A" in res.stderr  # the tail of its log
    assert "Traceback" not in res.stderr

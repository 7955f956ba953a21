"""`dc-servo simulate`: the documented JSON metrics, the --compare table, and two end-to-end subprocess runs.

The JSON values are checked against an independent recomputation (numpy, written here) from the signals of
core.engine.simulate on the same configuration; the engine is deterministic, so they agree to rounding.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dc_servo_friction.cli.main import main
from dc_servo_friction.core.controller import MODES
from dc_servo_friction.core.engine import simulate, with_overrides
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import SCALES

REPO = Path(__file__).resolve().parents[2]
DOCUMENTED_KEYS = (
    "mode",
    "reference",
    "rms_error_rad",
    "max_error_rad",
    "final_error_rad",
    "model_rms_error_rad",
    "stuck_fraction",
    "saturated_fraction",
    "sim_time_s",
    "wall_time_s",
    "realtime_factor",
)


def cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code) if isinstance(exc.code, int) else 0
    out, err = capsys.readouterr()
    return code, out, err


def independent_metrics(cfg: Config) -> dict[str, float]:
    """The documented metrics, recomputed with numpy from the engine's signals."""
    s = simulate(cfg).signals
    err = s["reference"] - s["theta"]
    v = cfg.analysis.stuck_velocity
    return {
        "rms_error_rad": float(np.sqrt(np.mean(err**2))),
        "max_error_rad": float(np.max(np.abs(err))),
        "final_error_rad": float(abs(err[-1])),
        "model_rms_error_rad": float(np.sqrt(np.mean((s["theta"] - s["model_theta"]) ** 2))),
        "stuck_fraction": float(np.mean((np.abs(s["reference_velocity"]) >= v) & (np.abs(s["omega"]) < v))),
        "saturated_fraction": float(np.mean(s["saturated"] > 0.5)),
        "sim_time_s": s["t"].size * cfg.control.dt_s,
    }


def test_json_has_the_documented_keys_and_values_that_match_the_engine(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_json = tmp_path / "m.json"
    code, out, err = cli(["simulate", "--duration", "0.2", "--json", str(out_json), "--quiet"], capsys)
    assert code == 0, err
    rows = json.loads(out_json.read_text(encoding="utf-8"))
    assert isinstance(rows, list)
    assert len(rows) == 1
    row = rows[0]
    for key in DOCUMENTED_KEYS:
        assert key in row, key
    cfg = Config.from_values({"reference.duration": 0.2})
    assert row["mode"] == cfg.compensation.mode
    assert row["reference"] == "paper"
    expected = independent_metrics(cfg)
    for key, value in expected.items():
        assert_allclose(row[key], value, rtol=1e-12, atol=1e-15, err_msg=key)
    assert row["sim_time_s"] == pytest.approx(0.201, rel=1e-12)  # 201 samples of 1 ms (t = 0 ... 0.2 s)
    assert row["wall_time_s"] > 0.0
    assert_allclose(row["realtime_factor"], row["sim_time_s"] / row["wall_time_s"], rtol=1e-9)
    assert cfg.compensation.mode in out  # the table row is printed too


def test_set_and_config_options_reach_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text("control:\n  Kp_schedule: fixed\n  Kp: 4.0\n", encoding="utf-8")
    out_json = tmp_path / "m.json"
    argv = ["simulate", "--config", str(cfg_file), "--set", "control.Kp=5", "--compensation", "none"]
    code, _, err = cli([*argv, "--reference", "sine", "--duration", "0.1", "--json", str(out_json), "--quiet"], capsys)
    assert code == 0, err
    (row,) = json.loads(out_json.read_text(encoding="utf-8"))
    assert row["mode"] == "none"
    assert row["reference"] == "sine"
    assert row["kp_v_per_rad"] == 5.0  # --set wins over the file
    expected = independent_metrics(
        Config.from_values(
            {
                "control.Kp_schedule": "fixed",
                "control.Kp": 5.0,
                "compensation.mode": "none",
                "reference.name": "sine",
                "reference.duration": 0.1,
            }
        )
    )
    assert_allclose(row["rms_error_rad"], expected["rms_error_rad"], rtol=1e-12)


def test_compare_prints_one_table_with_every_mode(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_json = tmp_path / "m.json"
    code, out, err = cli(["simulate", "--duration", "0.1", "--compare", "--json", str(out_json), "--quiet"], capsys)
    assert code == 0, err
    lines = out.splitlines()
    headers = [i for i, line in enumerate(lines) if "RMS e [rad]" in line]
    assert len(headers) == 1, out
    body = [line for line in lines[headers[0] + 2 :] if line.strip() and not line.startswith("*")]
    assert len(body) == len(MODES), out
    for mode, line in zip(MODES, body, strict=True):
        assert line.split()[2] == mode, line
    rows = json.loads(out_json.read_text(encoding="utf-8"))
    assert [r["mode"] for r in rows] == list(MODES)
    base = next(r for r in rows if r["mode"] == "none")["rms_error_rad"]
    # The "vs none" column is RMS(none) / RMS(mode), printed with one decimal.
    for r, line in zip(rows, body, strict=True):
        assert f"{base / r['rms_error_rad']:7.1f}x".strip() in line
    # Every mode's metrics are those of the engine on the same reference.
    for r in rows:
        cfg = with_overrides(Config.from_values({"reference.duration": 0.1}), compensation={"mode": r["mode"]})
        assert_allclose(r["rms_error_rad"], independent_metrics(cfg)["rms_error_rad"], rtol=1e-12, err_msg=r["mode"])


def test_compare_with_a_list_runs_only_those_modes(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = cli(["simulate", "--duration", "0.05", "--compare", "none,inverse_model", "--quiet"], capsys)
    assert code == 0, err
    assert out.count("RMS e [rad]") == 1
    assert " none " in out
    assert " inverse_model " in out
    assert "model_following" not in out


def test_scales_reference_runs_every_amplitude(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_json = tmp_path / "m.json"
    argv = ["simulate", "--reference", "scales", "--compensation", "none", "--duration", "0.05"]
    code, _, err = cli([*argv, "--json", str(out_json), "--quiet"], capsys)
    assert code == 0, err
    rows = json.loads(out_json.read_text(encoding="utf-8"))
    assert [r["amplitude_rad"] for r in rows] == list(SCALES)
    assert {r["reference"] for r in rows} == {"scales"}
    assert all(math.isfinite(r["rms_error_rad"]) for r in rows)


# --- end to end --------------------------------------------------------------------------------------------


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    exe = REPO / ".venv" / "bin" / "dc-servo"
    cmd = [str(exe), *args] if exe.exists() else [sys.executable, "-m", "dc_servo_friction.cli.main", *args]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=REPO, env=env, check=False)


def test_installed_entry_point_lists_subcommands_and_version() -> None:
    res = run_cli("--help")
    assert res.returncode == 0, res.stderr
    for name in ("simulate", "run", "analyze", "replay", "params"):
        assert name in res.stdout
    version = subprocess.run(
        [sys.executable, "-m", "dc_servo_friction.cli.main", "--version"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        check=False,
    )
    assert version.returncode == 0
    assert version.stdout.startswith("dc-servo ")


def test_installed_entry_point_refuses_a_bad_value_with_exit_2_and_one_line(tmp_path: Path) -> None:
    out_json = tmp_path / "m.json"
    res = run_cli("simulate", "--set", "drive.R_A=0", "--json", str(out_json))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "drive.R_A = 0.0 is out of range: expected finite numbers in (0, inf) ohm" in lines[0]
    assert "Traceback" not in res.stderr
    assert res.stdout == ""
    assert not out_json.exists()


@pytest.mark.parametrize("source", ["command", "measured"])
def test_simulate_fault_stall_reports_a_bumpless_resume(
    source: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "fault.json"
    argv = ["simulate", "--fault", "stall@2.3:2.0", "--json", str(out), "--quiet", "--duration", "5.5"]
    code, _, err = cli([*argv, "--set", f"compensation.u_hat_source={source}"], capsys)
    assert code == 0, err
    (row,) = json.loads(out.read_text(encoding="utf-8"))
    assert row["faults"] == ["stall@2.3:2"]
    assert row["post_fault_max_voltage_v"] <= 3.0
    assert row["post_fault_max_error_rad"] <= 1.1 * row["fault_end_error_rad"]


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--fault", "stall@2.3"], "--fault: fault 'stall@2.3': expected KIND@T:D"),
        (["--fault", "stall@1:1", "--out", "bags"], "--fault: runs with faults are not written as bags"),
    ],
)
def test_simulate_fault_refuses_in_one_line(
    extra: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(["simulate", "--quiet", *extra], capsys)
    assert code == 2
    assert err.strip().count("\n") == 0
    assert match in err

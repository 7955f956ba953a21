"""`dc-servo analyze`: metrics against values computed independently from the raw bag, plots, bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bag_support import mcap_records, short_run, storage_file

from dc_servo_friction.bag.writer import write_result_bag
from dc_servo_friction.cli.main import main


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("analyze")
    out = {}
    for mode in ("none", "inverse_model"):
        out[mode] = write_result_bag(short_run(mode, 1.0), root / mode)
    return out


def _independent_metrics(bag: Path) -> dict[str, float]:
    """Metrics from the arrays as decoded by mcap + mcap_ros2 (not our reader)."""
    recs, _ = mcap_records(storage_file(bag))
    cfg = json.loads(json.loads((bag / "custom_data.json").read_text())["config"])

    def col(topic: str, field: str) -> np.ndarray:
        return np.array([getattr(r, field)[0] for r in recs[topic]])

    ref, wref = col("/reference", "position"), col("/reference", "velocity")
    theta, omega, current = (
        col("/drive/state", "position"),
        col("/drive/state", "velocity"),
        col("/drive/state", "effort"),
    )
    model = col("/model/state", "position")
    u, u_comp = col("/drive/command", "effort"), col("/controller/compensation", "effort")
    err = ref - theta
    vstuck = cfg["analysis.stuck_velocity"]
    stuck = (np.abs(wref) >= vstuck) & (np.abs(omega) < vstuck)
    sat = (np.abs(u) >= 0.999 * cfg["drive.voltage_limit"]) | (np.abs(current) >= 0.999 * cfg["drive.current_limit"])
    dt = 1.0 / cfg["control.rate_hz"]
    return {
        "rms_error_rad": math.sqrt(float(np.mean(err**2))),
        "max_error_rad": float(np.max(np.abs(err))),
        "final_error_rad": abs(float(err[-1])),
        "model_rms_error_rad": math.sqrt(float(np.mean((theta - model) ** 2))),
        "stuck_fraction": float(np.mean(stuck)),
        "stuck_time_s": float(np.sum(stuck)) * dt,
        "saturated_fraction": float(np.mean(sat)),
        "compensation_rms_v": math.sqrt(float(np.mean(u_comp**2))),
        "compensation_max_v": float(np.max(np.abs(u_comp))),
        "voltage_rms_v": math.sqrt(float(np.mean(u**2))),
        "samples": float(theta.size),
    }


def test_metrics_match_independent_computation(bags: dict[str, Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "m.json"
    assert main(["analyze", str(bags["none"]), str(bags["inverse_model"]), "--json", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    doc = json.loads(out.read_text())
    rows = {r["compensation_mode"]: r for r in doc["bags"]}
    for mode, bag in bags.items():
        want = _independent_metrics(bag)
        for key, value in want.items():
            assert rows[mode][key] == pytest.approx(value, rel=1e-12, abs=1e-15), (mode, key)
        assert rows[mode]["loop"] is None  # offline bag: no loop timing
        assert rows[mode]["timing_mode"] == "offline"
    ratio = rows["none"]["rms_error_rad"] / rows["inverse_model"]["rms_error_rad"]
    assert rows["inverse_model"]["improvement_rms_vs_none"] == pytest.approx(ratio)
    assert rows["none"]["improvement_rms_vs_none"] == pytest.approx(1.0)
    assert "RMS vs none" in text and f"{ratio:.1f}x" in text


def test_single_bag_report_and_plots(bags: dict[str, Path], tmp_path: Path, capsys) -> None:
    plots = tmp_path / "plots"
    assert main(["analyze", str(bags["inverse_model"]), "--plot", str(plots), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "tracking error   RMS" in text and "vs no-load model" in text and "stuck" in text
    names = sorted(p.name for p in plots.glob("*.png"))
    assert names == sorted(
        [
            "fig2_position.png",
            "fig3_velocity.png",
            "voltage_compensation.png",
            "tracking_error.png",
            "friction_velocity.png",
        ]
    )
    for p in plots.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def _bad_inputs(tmp: Path, bag: Path) -> dict[str, tuple[list[str], str]]:
    (tmp / "notes.txt").write_text("not a bag")
    (tmp / "empty").mkdir()
    cut = tmp / "cut"
    cut.mkdir()
    data = storage_file(bag).read_bytes()
    (cut / "cut.mcap").write_bytes(data[: len(data) // 2])
    return {
        "missing": ([str(tmp / "missing")], "no such file or directory"),
        "file": ([str(tmp / "notes.txt")], "not a bag"),
        "empty dir": ([str(tmp / "empty")], "not a bag"),
        "truncated": ([str(cut)], "truncated bag"),
    }


@pytest.mark.parametrize("command", ["analyze", "replay"])
def test_bad_input_is_one_line_and_exit_2(command: str, bags: dict[str, Path], tmp_path: Path, capsys) -> None:
    for what, (args, text) in _bad_inputs(tmp_path, bags["none"]).items():
        code = main([command, *args])
        err = capsys.readouterr().err
        assert code == 2, what
        assert err.count("\n") == 1 and text in err and err.startswith(f"dc-servo {command}: error: "), (what, err)


def test_bad_input_from_the_shell_has_no_traceback(tmp_path: Path) -> None:
    (tmp_path / "x.txt").write_text("x")
    proc = subprocess.run(
        [sys.executable, "-m", "dc_servo_friction.cli.main", "analyze", str(tmp_path / "x.txt")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1


def test_truncated_bag_is_analysed_with_allow_truncated(bags: dict[str, Path], tmp_path: Path, capsys) -> None:
    cut = tmp_path / "cut"
    cut.mkdir()
    data = storage_file(bags["none"]).read_bytes()
    (cut / "cut.mcap").write_bytes(data[: len(data) - 100])
    assert main(["analyze", str(cut), "--allow-truncated", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "[TRUNCATED]" in captured.out and "truncated" in captured.err


def _strict_loads(text: str) -> object:
    def refuse(constant: str) -> object:
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def test_json_is_strict_null_where_no_finite_value(bags: dict[str, Path], tmp_path: Path, capsys) -> None:
    out = tmp_path / "one.json"
    # One bag without a `none` baseline: the improvement ratios are undefined.
    assert main(["analyze", str(bags["inverse_model"]), "--json", str(out), "--quiet"]) == 0
    capsys.readouterr()
    text = out.read_text()
    with pytest.raises(ValueError, match="non-standard JSON constant NaN"):
        _strict_loads('{"a": NaN}')  # the strict parser does refuse what json.dumps writes by default
    (row,) = _strict_loads(text)["bags"]  # type: ignore[index]
    assert row["improvement_rms_vs_none"] is None and row["improvement_max_vs_none"] is None
    assert row["rms_error_rad"] > 0 and row["samples"] == 1001


def test_help_says_json_is_strict(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["analyze", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "strict JSON" in text and "null" in text

"""`--config` of dc-servo simulate and run: a per-node section with schema keys is refused, never dropped."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from dc_servo_friction.cli.main import main

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "dc_servo.yaml"


def _file(tmp_path: Path, sections: dict[str, dict[str, object]]) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({name: {"ros__parameters": body} for name, body in sections.items()}))
    return path


@pytest.mark.parametrize("command", ["simulate", "run"])
def test_config_with_a_drive_section_is_refused_naming_section_and_keys(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str
) -> None:
    path = _file(tmp_path, {"/**": {"drive": {"J": 3e-4}}, "drive": {"drive": {"R_A": -7.0}, "timing": {"settle": 1}}})
    code = main([command, "--config", str(path), "--duration", "0.01", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2, err
    line = err.strip().splitlines()[-1]
    assert "section 'drive'" in line and "drive.R_A" in line and "timing.settle" in line, line
    assert "'/**'" in line
    assert not (tmp_path / "out").exists()


def test_sections_with_only_ros_parameters_are_accepted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _file(tmp_path, {"/**": {"reference": {"duration": 0.01}}, "model": {"use_sim_time": True}})
    assert main(["simulate", "--config", str(path), "--quiet"]) == 0, capsys.readouterr().err


def test_the_shipped_params_file_has_no_per_node_section() -> None:
    assert list(yaml.safe_load(SHIPPED.read_text())) == ["/**"]

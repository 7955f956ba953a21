"""Every limit is checked before work starts: one line on stderr, exit 2, nothing computed or started."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dc_servo_friction.cli.main import main
from dc_servo_friction.core.yamlstrict import MAX_DEPTH


def refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run the CLI in-process; assert exit 2 with exactly one line on stderr; return it."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code) if isinstance(exc.code, int) else 0
    out, err = capsys.readouterr()
    assert code == 2, (code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["run", "--duration", "1e6"], "needs 477 GiB"),
        (["simulate", "--duration", "1e9"], "budget 2 GiB"),
        (["run", "--domain-id", "-1"], "--domain-id -1: out of range: expected 0 to 232"),
        (["run", "--domain-id", "233"], "--domain-id 233: out of range"),
        (["run", "--rt-priority", "200"], "--rt-priority 200: out of range: expected 0 to 99"),
        (["run", "--rt-priority", "-5"], "--rt-priority -5: out of range"),
        (["run", "--timeout", "nan"], "--timeout nan: out of range: expected a finite time > 0 s"),
        (["run", "--timeout", "-1"], "--timeout -1.0: out of range"),
        (["run", "--out", "/proc/dc-servo-test"], "--out /proc/dc-servo-test: cannot write there"),
        (["simulate", "--out", "/proc/dc-servo-test"], "--out /proc/dc-servo-test: cannot write there"),
        (["simulate", "--json", "/proc/dc-servo-test.json"], "--json /proc/dc-servo-test.json: cannot write it"),
        (["simulate", "--set", "drive.J=1e3"], "drive.J = 1000"),
        (["simulate", "--set", "drive.K_phi=1e-6"], "the models are singular or non-finite"),
        (["simulate", "--set", "drive.R_A=1e300"], "the models are singular or non-finite"),
        (["simulate", "--set", "drive.L_A=1e-300"], "the models are singular or non-finite"),
        (["run", "--set", "drive.J=1e3"], "the models are singular or non-finite"),
    ],
)
def test_limits_are_refused_in_one_line(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    assert expected in refused([*argv, "--quiet"], capsys)
    assert list(tmp_path.iterdir()) == []  # nothing was written (no run directory, no bag)


@pytest.mark.parametrize("command", ["run", "simulate"])
def test_an_out_that_is_a_file_is_refused(command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    file = tmp_path / "a-file"
    file.write_text("x", encoding="utf-8")
    assert "cannot write there" in refused([command, "--out", str(file), "--quiet"], capsys)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only (mode 555) directory")
def test_an_out_in_a_read_only_directory_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    assert "cannot write there" in refused(["simulate", "--out", str(ro / "x"), "--quiet"], capsys)


def test_json_to_a_directory_is_refused_before_computing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "is a directory" in refused(["simulate", "--json", str(tmp_path), "--quiet"], capsys)


def test_duplicate_yaml_keys_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "dup.yaml"
    cfg.write_text("drive:\n  R_A: 1.0\n  R_A: 2.0\n", encoding="utf-8")
    line = refused(["simulate", "--config", str(cfg), "--quiet"], capsys)
    assert "duplicate key 'R_A' at line 3 (first at line 2)" in line


def test_deep_yaml_nesting_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "deep.yaml"
    cfg.write_text("a: " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    assert f"nesting deeper than {MAX_DEPTH} levels at line 1" in refused(["simulate", "--config", str(cfg)], capsys)

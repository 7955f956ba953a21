"""`dc-servo` input handling: bad files, keys, types and values are refused with exit code 2.

Every bad file, key, type or value is refused before anything starts, with exit code 2 and one line that
names the file, the key, the value and the allowed range.

The CLI runs in-process (``main(argv)``) with pytest's capsys; two end-to-end subprocess checks live in
test_simulate_cli.py.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dc_servo_friction import __version__
from dc_servo_friction.cli.main import SUBCOMMANDS, main


def cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run `dc-servo ARGV` in-process; return (exit code, stdout, stderr)."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: usage errors, --help, --version
        code = int(exc.code) if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(code: int, out: str, err: str, json_file: Path, *parts: str) -> None:
    """Exit 2, exactly one line on stderr naming every part, nothing run (no table, no JSON), no traceback."""
    assert code == 2, (code, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("dc-servo simulate: error: "), lines[0]
    for part in parts:
        assert part in lines[0], f"{part!r} not in {lines[0]!r}"
    assert "Traceback" not in err
    assert out == ""
    assert not json_file.exists()


YAML_CASES = {
    "r_a_zero": ("drive:\n  R_A: 0\n", ("drive.R_A", "0", "(0, inf) ohm")),
    "r_a_negative": ("drive:\n  R_A: -2.0\n", ("drive.R_A", "-2.0", "(0, inf) ohm")),
    "j_zero": ("drive:\n  J: 0.0\n", ("drive.J", "0.0", "(0, inf) kg*m^2")),
    "vs_zero": ("friction:\n  vs: 0.0\n", ("friction.vs", "0.0", "(0, inf) rad/s")),
    "rate_zero": ("control:\n  rate_hz: 0\n", ("control.rate_hz", "0", "[1, 100000] Hz")),
    "rate_negative": ("control:\n  rate_hz: -1000.0\n", ("control.rate_hz", "-1000.0", "[1, 100000] Hz")),
    "nan": ("friction:\n  sigma0: .nan\n", ("friction.sigma0", "nan", "(0, inf) N*m/rad")),
    "inf": ("drive:\n  L_A: .inf\n", ("drive.L_A", "inf", "(0, inf) H")),
    "wrong_type": ("drive:\n  R_A: two\n", ("drive.R_A", "'two'", "wrong type", "(0, inf) ohm")),
    "wrong_type_bool": ("friction:\n  enabled: maybe\n", ("friction.enabled", "'maybe'", "true or false")),
    "unknown_key": ("drive:\n  R_a: 2.0\n", ("unknown parameter", "'drive.R_a'", "did you mean drive.R_A?")),
    "unknown_mode": (
        "compensation:\n  mode: inverse\n",
        ("compensation.mode", "'inverse'", "one of none, inverse_model", "did you mean inverse_model?"),
    ),
    "ros_params_file": (
        "/**:\n  ros__parameters:\n    drive:\n      K_phi: -0.1\n",
        ("drive.K_phi", "-0.1", "(0, inf) N*m/A"),
    ),
    "invalid_yaml": ("drive: [1, 2\n", ("invalid YAML", "line")),
    "not_a_mapping": ("- 1\n- 2\n", ("mapping",)),
    # Cross-field rule: the file that holds the bad values must be named too.
    "fs_below_fc": ("friction:\n  Fc: 0.03\n  Fs: 0.02\n", ("friction.Fs", "0.02", "friction.Fc", "0.03")),
    # An integer too large for a float (YAML has no size limit).
    "huge_integer": ("drive:\n  R_A: 1" + "0" * 400 + "\n", ("drive.R_A",)),
}


@pytest.mark.parametrize("case", sorted(YAML_CASES))
def test_bad_config_file_is_refused_with_one_line_naming_file_key_value_and_range(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text, parts = YAML_CASES[case]
    cfg = tmp_path / f"{case}.yaml"
    cfg.write_text(text, encoding="utf-8")
    out_json = tmp_path / "out.json"
    code, out, err = cli(["simulate", "--config", str(cfg), "--duration", "0.05", "--json", str(out_json)], capsys)
    assert_refused(code, out, err, out_json, str(cfg), *parts)


def test_missing_config_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "missing.yaml"
    out_json = tmp_path / "out.json"
    code, out, err = cli(["simulate", "--config", str(missing), "--json", str(out_json)], capsys)
    assert_refused(code, out, err, out_json, str(missing), "cannot read config file")


def test_directory_as_config_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_json = tmp_path / "out.json"
    code, out, err = cli(["simulate", "--config", str(tmp_path), "--json", str(out_json)], capsys)
    assert_refused(code, out, err, out_json, str(tmp_path), "cannot read config file")


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root reads files whatever their mode")
def test_unreadable_config_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "secret.yaml"
    cfg.write_text("drive:\n  R_A: 2.0\n", encoding="utf-8")
    cfg.chmod(0)
    out_json = tmp_path / "out.json"
    try:
        code, out, err = cli(["simulate", "--config", str(cfg), "--json", str(out_json)], capsys)
    finally:
        cfg.chmod(0o600)
    assert_refused(code, out, err, out_json, str(cfg), "cannot read config file", "ermission")


SET_CASES = {
    "r_a_zero": (["--set", "drive.R_A=0"], ("drive.R_A", "0.0", "(0, inf) ohm")),
    "j_negative": (["--set", "drive.J=-1e-4"], ("drive.J", "-0.0001", "(0, inf) kg*m^2")),
    "fs_below_fc": (["--set", "friction.Fs=0.01"], ("friction.Fs", "0.01", "friction.Fc", "0.02")),
    "vs_zero": (["--set", "friction.vs=0"], ("friction.vs", "0.0", "(0, inf) rad/s")),
    "rate_zero": (["--set", "control.rate_hz=0"], ("control.rate_hz", "0.0", "[1, 100000] Hz")),
    "nan": (["--set", "drive.R_A=nan"], ("drive.R_A", "nan", "(0, inf) ohm")),
    "inf": (["--set", "friction.Fc=inf"], ("friction.Fc", "inf", "(0, inf) N*m")),
    "wrong_type": (["--set", "drive.substeps=2.5"], ("drive.substeps", "'2.5'", "wrong type", "[1, 1000]")),
    "unknown_key": (
        ["--set", "friction.sigma_0=1e3"],
        ("unknown parameter", "'friction.sigma_0'", "did you mean friction.sigma0?"),
    ),
    "no_equals": (["--set", "drive.R_A"], ("--set", "'drive.R_A'", "key=value")),
    "bad_mode": (["--compensation", "inverse"], ("compensation.mode", "'inverse'", "did you mean inverse_model?")),
    "bad_reference": (
        ["--reference", "circle"],
        ("reference.name", "'circle'", "one of paper, sine, trapezoid, steps"),
    ),
    "negative_duration": (["--duration", "-1"], ("reference.duration", "-1.0", "[0, inf) s")),
    "nan_duration": (["--duration", "nan"], ("reference.duration", "nan")),
    "bad_compare_mode": (["--compare", "none,magic"], ("--compare", "'magic'", "inverse_model")),
}


@pytest.mark.parametrize("case", sorted(SET_CASES))
def test_bad_option_value_is_refused_with_one_line_naming_key_value_and_range(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args, parts = SET_CASES[case]
    out_json = tmp_path / "out.json"
    code, out, err = cli(["simulate", *args, "--json", str(out_json)], capsys)
    assert_refused(code, out, err, out_json, *parts)


def test_a_bad_value_in_the_file_is_refused_even_if_set_overrides_another_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text("friction:\n  vs: -0.1\n", encoding="utf-8")
    out_json = tmp_path / "out.json"
    code, out, err = cli(["simulate", "--config", str(cfg), "--set", "drive.R_A=2.5", "--json", str(out_json)], capsys)
    assert_refused(code, out, err, out_json, str(cfg), "friction.vs", "-0.1")


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--duration", "abc"],
        ["simulate", "--bogus"],
        ["simulate", "--storage", "zip"],
        ["simulat"],
        ["simulate", "extra-positional"],
    ],
)
def test_bad_arguments_print_usage_and_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = cli(argv, capsys)
    assert code == 2
    assert "usage: dc-servo" in err
    assert "error:" in err
    assert "Traceback" not in err
    assert out == ""


def test_no_subcommand_prints_help_and_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli([], capsys)
    assert code == 2
    assert "usage: dc-servo" in out


def test_help_lists_every_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(["--help"], capsys)
    assert code == 0
    for name in ("simulate", "run", "analyze", "replay", "play", "topics", "echo", "params"):
        assert name in out, name
    assert {name for name, _ in SUBCOMMANDS} >= {"simulate", "run", "analyze", "params"}


def test_simulate_help_documents_the_options(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(["simulate", "--help"], capsys)
    assert code == 0
    for option in ("--config", "--set", "--reference", "--compensation", "--duration", "--compare", "--json", "--out"):
        assert option in out, option


def test_version_prints_the_package_version(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(["--version"], capsys)
    assert code == 0
    assert out.strip() == f"dc-servo {__version__}"


def test_params_lists_every_key_with_unit_and_range(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = cli(["params", "drive"], capsys)
    assert code == 0
    assert "drive.R_A = 2.0 [ohm]  finite numbers in (0, inf) ohm" in out
    assert "friction." not in out

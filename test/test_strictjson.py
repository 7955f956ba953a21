"""Every JSON document the package writes is strict: non-finite numbers become null."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from dc_servo_friction import strictjson


def _refuse(name: str) -> None:
    msg = f"{name} in strict JSON"
    raise ValueError(msg)


def test_non_finite_numbers_become_null_at_any_depth() -> None:
    doc = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], 3: (2.5, "x")}
    text = strictjson.dumps(doc, sort_keys=True)
    assert json.loads(text, parse_constant=_refuse) == {"3": [2.5, "x"], "a": None, "b": [1.0, None, {"c": None}]}


def test_simulate_json_parses_with_a_strict_parser(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    cmd = [sys.executable, "-m", "dc_servo_friction.cli.main", "simulate", "--duration", "0.2", "--quiet"]
    subprocess.run([*cmd, "--compensation", "none", "--json", str(out)], check=True, capture_output=True, timeout=300)
    rows = json.loads(out.read_text(), parse_constant=_refuse)
    assert rows and math.isfinite(rows[0]["rms_error_rad"])


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_a_bare_non_finite_number_is_null(value: float) -> None:
    assert strictjson.dumps(value) == "null"

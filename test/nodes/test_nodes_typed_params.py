"""Typed parameter structs cover their schema group; the TIMING_JSON line is strict JSON."""

from __future__ import annotations

import json
import math
from dataclasses import fields

import pytest

from dc_servo_friction.contract import TIMING_JSON, timing_report_in, timing_report_line
from dc_servo_friction.core.schema import SCHEMA, ConfigError
from dc_servo_friction.core.timing import Stats, TimingParams


def _group(name: str) -> set[str]:
    return {s.key.partition(".")[2] for s in SCHEMA if s.key.startswith(name + ".")}


def test_timing_params_has_one_typed_field_per_timing_key() -> None:
    assert {f.name for f in fields(TimingParams)} == _group("timing")
    t = TimingParams.from_values({"timing.mode": "lockstep", "timing.model_lead": 5})
    assert t.lockstep and t.model_lead == 5 and isinstance(t.model_lead, int)
    assert t.busy_wait == 5.0e-5 and isinstance(t.exit_when_done, bool)
    with pytest.raises(ConfigError, match=r"timing\.phase"):
        TimingParams.from_values({"timing.phase": 2.0})


def test_recorder_params_has_one_typed_field_per_recorder_key() -> None:
    pytest.importorskip("rclpy")
    from dc_servo_friction.nodes.recorder import RecorderParams

    assert {f.name for f in fields(RecorderParams)} == _group("recorder")
    p = RecorderParams.from_values({"recorder.output": "bag", "recorder.queue_size": 1000})
    assert p.output == "bag" and p.queue_size == 1000 and p.storage == "mcap"


def _strict(text: str) -> object:
    def refuse(name: str) -> object:
        raise ValueError(name)

    return json.loads(text, parse_constant=refuse)


def test_timing_json_line_is_strict_json_with_null_for_non_finite_numbers() -> None:
    empty = Stats().run()  # no sample: non-finite percentiles
    report = {"node": "drive", "samples": 0, "jitter_s": empty, "x": [math.inf, 1.5], "n": {"a": -math.inf}}
    line = timing_report_line(report)
    assert line.startswith(TIMING_JSON)
    parsed = _strict(line.removeprefix(TIMING_JSON))
    assert parsed == timing_report_in("noise\n" + line + "\n")
    assert isinstance(parsed, dict)
    assert parsed["x"] == [None, 1.5] and parsed["n"] == {"a": None}
    assert parsed["jitter_s"] == {"n": 0.0, "p50": None, "p99": None, "max": None}
    with pytest.raises(ValueError, match="NaN"):
        timing_report_in(TIMING_JSON + '{"a": NaN}')


def test_a_required_key_left_empty_is_refused_naming_it() -> None:
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from dc_servo_friction.core.schema import keys_for_node
    from dc_servo_friction.nodes.parameters import start_values

    with pytest.raises(ConfigError, match=r"recorder\.output is not set"):
        start_values(keys_for_node("recorder"), {})
    got = start_values(keys_for_node("recorder"), {"recorder.output": Parameter("recorder.output", value="b")})
    assert got["recorder.output"] == "b" and "timing.model_lead" not in got

"""config/dc_servo.yaml holds every schema key with its default, in ROS params-file form."""

from __future__ import annotations

from pathlib import Path

import yaml

from dc_servo_friction.core.schema import SCHEMA, flatten, load_config_file

CONFIG = Path(__file__).resolve().parents[2] / "config" / "dc_servo.yaml"


def _default(value: object) -> object:
    return list(value) if isinstance(value, (list, tuple)) else value


def test_params_file_equals_schema_defaults() -> None:
    doc = yaml.safe_load(CONFIG.read_text(encoding="utf-8"))
    shared = flatten(doc["/**"]["ros__parameters"])
    expected = {spec.key: _default(spec.default) for spec in SCHEMA}
    assert shared == expected
    for node, body in doc.items():
        if node == "/**":
            continue
        for key, value in flatten(body["ros__parameters"]).items():
            if key in expected:
                assert value == expected[key], f"{node}: {key}"


def test_params_file_is_read_by_the_cli_loader() -> None:
    values = load_config_file(CONFIG)
    assert values == {spec.key: _default(spec.default) for spec in SCHEMA}
    assert load_config_file(CONFIG, node_name="drive")["timing.drive_state_subscribers"] == 1

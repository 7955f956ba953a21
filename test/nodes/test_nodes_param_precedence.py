"""``--params-file config/dc_servo.yaml -p key:=value``: the ``-p`` value wins for every key of the shipped file.

rcl stores a command-line ``-p`` under ``/**``; a node's own section in a params file would beat it. The
shipped file keeps everything under ``/**``, so the override wins, for each node and each key.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")

from dc_servo_friction.core.names import NODE_NAMES
from dc_servo_friction.core.schema import SPECS, Value, flatten

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "dc_servo.yaml"


def _other(value: Value) -> Value:
    """A value of the same type that differs from ``value``."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return value + 0.5
    if isinstance(value, str):
        return value + "x"
    return [float(v) + 1.0 for v in value]


def _text(value: Value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list):
        return "[" + ",".join(repr(v) for v in value) + "]"
    if isinstance(value, str):
        return f"'{value}'"
    return repr(value)


@pytest.mark.parametrize("node_name", NODE_NAMES)
def test_a_command_line_override_beats_the_shipped_file_for_every_key(node_name: str) -> None:
    import rclpy
    from rclpy.context import Context

    shipped = flatten(yaml.safe_load(SHIPPED.read_text())["/**"]["ros__parameters"])
    assert set(shipped) == set(SPECS)
    wanted = {key: _other(value) for key, value in shipped.items()}
    args = ["--ros-args", "--params-file", str(SHIPPED)]
    for key, value in wanted.items():
        args += ["-p", f"{key}:={_text(value)}"]
    context = Context()
    rclpy.init(args=args, context=context)
    try:
        node = rclpy.create_node(node_name, context=context, start_parameter_services=False)
        overrides = {name: p.value for name, p in node._parameter_overrides.items()}
        node.destroy_node()
    finally:
        context.try_shutdown()
    for key, value in wanted.items():
        got = overrides[key]
        assert (list(got) if isinstance(value, list) else got) == value, key

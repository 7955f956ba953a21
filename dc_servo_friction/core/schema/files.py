"""Parameter files and ``--set`` options: nested and dotted keys, ROS params files, validated values.

Part of :mod:`dc_servo_friction.core.schema`; import the names from there.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from dc_servo_friction.core.schema.spec import ConfigError, Value
from dc_servo_friction.core.schema.table import SPECS, validate_value


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested mappings into dotted keys (``{'drive': {'R_A': 2}}`` -> ``{'drive.R_A': 2}``)."""
    flat: dict[str, Any] = {}
    for name, item in tree.items():
        key = f"{prefix}{name}"
        if isinstance(item, Mapping):
            flat.update(flatten(item, key + "."))
        else:
            flat[key] = item
    return flat


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys to nested mappings (``{'drive.R_A': 2}`` -> ``{'drive': {'R_A': 2}}``): :func:`flatten` undone."""
    tree: dict[str, Any] = {}
    for key, value in values.items():
        node = tree
        *groups, leaf = key.split(".")
        for g in groups:
            node = node.setdefault(g, {})
        node[leaf] = value
    return tree


def _extract_ros_parameters(data: Mapping[str, Any], node_name: str | None) -> dict[str, Any]:
    """Merge ``/**`` and per-node ``ros__parameters`` sections of a ROS parameter file."""
    merged: dict[str, Any] = {}
    sections = ["/**"] + ([node_name, "/" + node_name] if node_name else [])
    for section in sections:
        body = data.get(section)
        if isinstance(body, Mapping) and isinstance(body.get("ros__parameters"), Mapping):
            merged.update(flatten(body["ros__parameters"]))
    return merged


def _refuse_node_sections(file: Path, data: Mapping[str, Any]) -> None:
    """Raise ConfigError naming the first per-node section of ``data`` that holds schema keys."""
    for section, body in data.items():
        if section == "/**" or not isinstance(body, Mapping):
            continue
        keys = [k for k in flatten(body.get("ros__parameters") or {}) if k in SPECS]
        if keys:
            msg = (
                f"{file}: section {section!r} sets {', '.join(keys)} for one node only; this command applies one "
                "set of values to every node: move them under '/**' (each node uses only the keys it declares)"
            )
            raise ConfigError(msg)


def load_config_file(
    path: str | Path, node_name: str | None = None, *, refuse_node_sections: bool = False
) -> dict[str, Value]:
    """Read a YAML file in ROS parameter-file form (or plain nested form) and validate it.

    Only keys of the schema are returned. Per-node sections other than ``/**`` may hold node-only
    parameters (timing, recorder output); those are ignored here unless ``node_name`` selects
    them, in which case their unknown keys are left for the node to check. With
    ``refuse_node_sections`` a per-node section holding schema keys is refused instead (a reader
    that applies one set of values to every node would otherwise drop them silently).

    Raises:
        ConfigError: missing or unreadable file, invalid YAML, unknown key, bad value. The
            message names the file, the key, the value and the allowed range.
    """
    import yaml  # local: only file loading needs PyYAML

    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        msg = f"{file}: cannot read config file: {exc.strerror or exc}"
        raise ConfigError(msg) from None
    from dc_servo_friction.core.yamlstrict import StrictYamlError, load

    try:
        data = load(text)
    except StrictYamlError as exc:
        msg = f"{file}: {exc}"
        raise ConfigError(msg) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        msg = f"{file}: invalid YAML{where}: {getattr(exc, 'problem', exc)}"
        raise ConfigError(msg) from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        msg = f"{file}: expected a mapping of parameters at the top level"
        raise ConfigError(msg)
    is_ros = any(isinstance(v, Mapping) and "ros__parameters" in v for v in data.values())
    if is_ros:
        if refuse_node_sections:
            _refuse_node_sections(file, data)
        shared = _extract_ros_parameters({"/**": data.get("/**", {})}, None)
        node_only = _extract_ros_parameters(data, node_name) if node_name else {}
        raw = {**shared, **{k: v for k, v in node_only.items() if k in SPECS}}
    else:
        raw = flatten(data)
    out: dict[str, Value] = {}
    for key, value in raw.items():
        try:
            out[key] = validate_value(key, value)
        except ConfigError as exc:
            msg = f"{file}: {exc}"
            raise ConfigError(msg) from None
    return out


def parse_set(items: Iterable[str]) -> dict[str, Value]:
    """Parse ``key=value`` strings from ``--set`` into validated values."""
    out: dict[str, Value] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            msg = f"--set {item!r}: expected key=value"
            raise ConfigError(msg)
        key = key.strip()
        out[key] = validate_value(key, text.strip())
    return out

"""ROS parameters of a node, from the one schema: descriptors, the values at start, runtime changes.

Each node declares exactly the keys of :func:`~dc_servo_friction.core.schema.keys_for_node`, each
with a ``ParameterDescriptor`` (description with unit and range, range, read_only). The values are
validated by the core (:func:`~dc_servo_friction.core.schema.validate_value` and
``Config.from_values``) before they are declared; an invalid value ends the process with exit code
2 and the core's one-line message. Runtime changes are validated as a whole new set of values and
applied only if all of it is valid.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import SCHEMA, SPECS, ConfigError, ParamSpec, Value, suggest, validate_value

#: Groups of the schema; an override in one of them that is not a key is a typo and refused.
SCHEMA_GROUPS = frozenset(spec.key.partition(".")[0] for spec in SCHEMA)
#: ROS's own parameters a node may receive.
ROS_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
_KINDS: dict[type, int] = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
    list: ParameterType.PARAMETER_DOUBLE_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ParameterDescriptor of one schema entry (type, description with unit and range, read_only)."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    desc = ParameterDescriptor(
        name=spec.key,
        type=_KINDS[spec.kind],
        description=f"{spec.description}{unit}",
        additional_constraints=f"allowed: {spec.range_text()}",
        read_only=spec.read_only,
    )
    bounded = spec.low is not None or spec.high is not None
    if spec.kind is float and bounded:
        # ROS ranges are closed: an open lower bound becomes the next double above it, so the range
        # accepts exactly what the core accepts; a missing bound is infinite (shown as inf).
        lo = -math.inf if spec.low is None else float(spec.low)
        if spec.low is not None and spec.low_open:
            lo = math.nextafter(lo, math.inf)
        hi = math.inf if spec.high is None else float(spec.high)
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    elif spec.kind is int and bounded:
        lo_i = -(2**63) if spec.low is None else int(spec.low)
        hi_i = 2**63 - 1 if spec.high is None else int(spec.high)
        desc.integer_range = [IntegerRange(from_value=lo_i, to_value=hi_i, step=1)]
    return desc


def plain(value: Any) -> Any:
    """A parameter value as a plain Python value (arrays become lists)."""
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return list(value)


def start_values(keys: Iterable[str], overrides: Mapping[str, Parameter]) -> dict[str, Value]:
    """The values of ``keys`` a node starts with: schema defaults updated by the overrides.

    Every override naming a schema key is validated, also one the node does not declare (a bad value
    in a shared params file is refused by every node); an override in a schema group that is no
    key is refused as a typo.

    Raises:
        ConfigError: An override is invalid, a cross-field rule fails, or a required key is unset.
    """
    values: dict[str, Value] = {key: plain(SPECS[key].default) for key in keys}
    for key, param in overrides.items():
        if key in SPECS:
            value = validate_value(key, plain(param.value))
            if key in values:
                values[key] = value
        elif key.partition(".")[0] in SCHEMA_GROUPS and key not in ROS_PARAMETERS:
            msg = f"unknown parameter {key!r}{suggest(key)}"
            raise ConfigError(msg)
    for key, value in values.items():
        if SPECS[key].required and not value:
            msg = f"{key} is not set: expected -p {key}:=<{SPECS[key].description.partition(';')[0]}>"
            raise ConfigError(msg)
    Config.from_values(values)  # cross-field rules (Fs >= Fc, table shape) before anything starts
    return values


def changed_values(
    values: Mapping[str, Value], params: Iterable[Parameter], config: Config | None = None
) -> tuple[dict[str, Value], Config]:
    """``values`` with a runtime change applied, each value validated and the whole set checked.

    Parameters the node does not hold are left to ROS (it refuses undeclared names). ``config``, the
    Config of ``values``, lets only the changed groups be built again (:meth:`Config.with_values`).

    Returns:
        The new values and their Config (built once: the node applies it as it is).

    Raises:
        ConfigError: A parameter is read-only or invalid, or the new set breaks a cross-field rule.
    """
    new = dict(values)
    changes: dict[str, Value] = {}
    for p in params:
        if p.name not in new:
            continue
        if SPECS[p.name].read_only:
            msg = f"{p.name} is read-only"
            raise ConfigError(msg)
        new[p.name] = changes[p.name] = validate_value(p.name, plain(p.value))
    return new, Config.from_values(new) if config is None else config.with_values(changes)

"""The one parameter schema: names, types, defaults, units, ranges and descriptions.

Every configurable value of the system is declared here exactly once. The YAML files in
``config/``, the ``--set key=value`` options of the CLI and the ROS parameters of the nodes
all use these dotted keys (``drive.R_A``, ``friction.Fs``, ...), which follow the paper's
symbols. The nodes turn each :class:`ParamSpec` into a ``ParameterDescriptor``; the CLI and the
offline engine call :func:`validate_value` and :func:`load_config_file` directly.

The schema is a package of four parts, one concern each, so that the long table does not share a file
with the code that reads it: :mod:`~dc_servo_friction.core.schema.spec` (the
declaration and the check of one value), :mod:`~dc_servo_friction.core.schema.table` (the table and
its look-ups), :mod:`~dc_servo_friction.core.schema.nodes` (the key set of each node) and
:mod:`~dc_servo_friction.core.schema.files` (parameter files and ``--set``). Import every name from
here: ``from dc_servo_friction.core.schema import SCHEMA, validate_value``.
"""

from __future__ import annotations

from dc_servo_friction.core.schema.files import flatten, load_config_file, nest, parse_set
from dc_servo_friction.core.schema.nodes import NODE_KEYS, OWNERS, keys_for_node, node_only_keys, nodes_of, owned_keys
from dc_servo_friction.core.schema.spec import ConfigError, ParamSpec, Value, check_value
from dc_servo_friction.core.schema.table import (
    NODE_ONLY_GROUPS,
    SCHEMA,
    SPECS,
    defaults,
    group_values,
    resolve,
    spec_for,
    suggest,
    validate_value,
)

__all__ = [
    "NODE_KEYS",
    "NODE_ONLY_GROUPS",
    "OWNERS",
    "SCHEMA",
    "SPECS",
    "ConfigError",
    "ParamSpec",
    "Value",
    "check_value",
    "defaults",
    "flatten",
    "group_values",
    "keys_for_node",
    "load_config_file",
    "nest",
    "node_only_keys",
    "nodes_of",
    "owned_keys",
    "parse_set",
    "resolve",
    "spec_for",
    "suggest",
    "validate_value",
]

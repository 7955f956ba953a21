"""Strict YAML for parameter files: duplicate keys and excessive nesting are refused (no rclpy).

PyYAML's ``safe_load`` keeps the last of duplicate keys without a word and recurses once per
nesting level (a deeply nested file ends in RecursionError). :func:`load` first walks the event
stream (no recursion) to bound the depth, then composes with a loader whose mappings refuse a key
that appears twice.
"""

from __future__ import annotations

from typing import Any

import yaml

#: Deepest nesting of mappings and sequences a parameter file may have (a ROS params file needs 4).
MAX_DEPTH = 32


class StrictYamlError(ValueError):
    """A duplicate key or too deep nesting, with the line it was found at."""


class _StrictLoader(yaml.SafeLoader):
    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            line = key_node.start_mark.line + 1
            if key in seen:
                msg = f"duplicate key {key!r} at line {line} (first at line {seen[key]})"
                raise StrictYamlError(msg)
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


def load(text: str) -> Any:
    """Parse ``text`` like ``yaml.safe_load``, refusing duplicate keys and nesting beyond MAX_DEPTH.

    Raises:
        StrictYamlError: A duplicate key or too deep nesting.
        yaml.YAMLError: Invalid YAML.
    """
    depth = 0
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_DEPTH:
                mark = event.start_mark
                where = f" at line {mark.line + 1}" if mark is not None else ""
                msg = f"nesting deeper than {MAX_DEPTH} levels{where}"
                raise StrictYamlError(msg)
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
    return yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass

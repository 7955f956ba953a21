"""`dc-servo params`: the parameter schema as a table (the same keys as YAML, --set and ROS parameters)."""

from __future__ import annotations

import argparse

from dc_servo_friction.core.schema import SCHEMA


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo params`."""
    parser.add_argument("prefix", nargs="?", default="", help="only keys starting with this, e.g. friction")


def run(args: argparse.Namespace) -> int:
    """Print every parameter: key, default, unit, range, description."""
    for spec in SCHEMA:
        if not spec.key.startswith(args.prefix):
            continue
        ro = " (read-only at run time)" if spec.read_only else ""
        print(f"{spec.key} = {spec.default!r} [{spec.unit or '-'}]  {spec.range_text()}{ro}\n    {spec.description}")
    return 0

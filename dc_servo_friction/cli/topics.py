"""`dc-servo topics` (placeholder until its issue lands)."""

from __future__ import annotations

import argparse

from dc_servo_friction.cli.common import CliError


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo topics`."""
    parser.add_argument("args", nargs="*", help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    """Not available yet."""
    raise CliError("'topics' is not implemented yet")

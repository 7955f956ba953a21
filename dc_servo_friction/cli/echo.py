"""`dc-servo echo` (placeholder until its issue lands)."""

from __future__ import annotations

import argparse

from dc_servo_friction.cli.common import CliError


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo echo`."""
    parser.add_argument("args", nargs="*", help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    """Not available yet."""
    raise CliError("'echo' is not implemented yet")

"""`dc-servo replay BAG`: recompute the controller's commands from a bag and compare.

Exit 0 if every recomputed command is within ``--tolerance`` of the recorded one, 1 if not, 2 on
bad input (missing path, not a bag, no configuration or commands in it). See
:mod:`dc_servo_friction.analysis.replay` for the hold semantics of real-time bags.
"""

from __future__ import annotations

import argparse

from dc_servo_friction.cli.analyze import BAG_HELP
from dc_servo_friction.cli.common import CliError


def add_parser(parser: argparse.ArgumentParser) -> None:
    """Register the options of `dc-servo replay`."""
    from dc_servo_friction.analysis.replay import DEFAULT_TOLERANCE_V

    parser.add_argument("bag", metavar="BAG", help=BAG_HELP)
    parser.add_argument(
        "--tolerance",
        type=float,
        default=DEFAULT_TOLERANCE_V,
        metavar="V",
        help=f"largest accepted |recomputed - recorded| command [V] (default {DEFAULT_TOLERANCE_V:g})",
    )
    parser.add_argument("--allow-truncated", action="store_true", help="replay what an unfinished recording holds")
    parser.add_argument("--namespace", metavar="NS", help="namespace of the contract topics (default: the only one)")


def run(args: argparse.Namespace) -> int:
    """Replay the bag; exit 0 within tolerance, 1 otherwise, 2 on bad input."""
    import math

    from dc_servo_friction.analysis.replay import format_replay, replay
    from dc_servo_friction.bag.align import read_bag
    from dc_servo_friction.bag.errors import BagError

    if not (args.tolerance >= 0.0 and math.isfinite(args.tolerance)):
        raise CliError(f"--tolerance {args.tolerance!r}: expected a finite value >= 0 V")
    try:
        data = read_bag(
            args.bag,
            namespace=args.namespace,
            allow_truncated=args.allow_truncated,
            require=("reference", "drive/state", "drive/command"),
        )
        result = replay(data, args.tolerance)
    except BagError as exc:
        raise CliError(str(exc)) from None
    print(format_replay(data, result))
    return 0 if result.ok else 1

"""`dc-servo`: the user-facing command line.

Subcommands live in their own modules (``dc_servo_friction.cli.<name>``), each with
``add_parser(subparsers)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence

from dc_servo_friction import __version__
from dc_servo_friction.cli.common import CliError

SUBCOMMANDS: tuple[tuple[str, str], ...] = (
    ("simulate", "run the closed loop offline in one process and write its bag and metrics"),
    ("sweep", "run the offline engine over grids and random samples of parameters; one table row per run"),
    ("run", "run the five ROS nodes (no launch file; the loop nodes composed), record a bag and print its analysis"),
    ("analyze", "metrics, comparison table and plots of recorded bags"),
    ("replay", "recompute the controller's commands from a bag and compare with the recorded ones"),
    ("play", "republish a bag's topics with their recorded timing"),
    ("topics", "list the topic contract and the live topics"),
    ("echo", "print the messages of one live topic like `ros2 topic echo`"),
    ("params", "list every parameter with its unit, default, range and description"),
)


def build_parser() -> argparse.ArgumentParser:
    """Return the parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="dc-servo",
        description="DC servo drive with LuGre friction and the non-model-based friction compensation of "
        "Dumitriu et al. (u_comp = u_hat_A - u_A0).",
    )
    parser.add_argument("--version", action="version", version=f"dc-servo {__version__}")
    subs = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in SUBCOMMANDS:
        module = importlib.import_module(f"dc_servo_friction.cli.{name}")
        sub = subs.add_parser(name, help=help_text, description=help_text)
        module.add_parser(sub)
        sub.set_defaults(_run=module.run)
    return parser


#: Exit code when the reader of stdout goes away, as for a process ended by SIGPIPE (``yes | head``).
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `dc-servo`; returns the exit code.

    Without ``argv`` (the command line of the `dc-servo` process) the process is ours from its start
    (:func:`~dc_servo_friction.rosenv.claim_process`); with ``argv`` it may be someone else's.

    When the reader of stdout goes away (``dc-servo params | head``), the command ends quietly with
    :data:`EXIT_BROKEN_PIPE`: no traceback, and whatever it still had to say goes to /dev/null.
    """
    if argv is None:  # the `dc-servo` command itself: a process of its own
        from dc_servo_friction.rosenv import claim_process

        claim_process()
    try:
        code = _dispatch(argv)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's flush at exit
    except BrokenPipeError:
        # Python flushes stdout again at exit; point it at /dev/null so that flush cannot fail too.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_BROKEN_PIPE
    return code


def _dispatch(argv: Sequence[str] | None) -> int:
    """Parse the arguments and run the subcommand."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args))
    except CliError as exc:
        print(f"dc-servo {args.command}: error: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        print(f"dc-servo {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

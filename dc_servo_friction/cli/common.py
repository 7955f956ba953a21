"""Options and helpers shared by the `dc-servo` subcommands (config loading, errors, progress)."""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

from dc_servo_friction.core.limits import check_numerics
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import ConfigError, Value, load_config_file, parse_set, validate_value

#: Exit code for bad input (usage, config, files), as argparse uses.
EXIT_USAGE = 2


class CliError(Exception):
    """A user-facing error: printed as one line, exit code ``code``."""

    def __init__(self, message: str, code: int = EXIT_USAGE) -> None:
        """Store the message and the exit code."""
        super().__init__(message)
        self.code = code


def add_set_option(parser: argparse.ArgumentParser, example: str = "drive.R_A=2.5") -> None:
    """Add --set KEY=VALUE (repeatable; collected in ``args.sets``, parsed by schema.parse_set)."""
    parser.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        dest="sets",
        help=f"override one parameter by its dotted key, e.g. {example} (repeatable)",
    )


def set_overrides(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Value]:
    """The validated values of --set (:func:`add_set_option`); a bad one ends with the usage error (exit 2)."""
    try:
        return parse_set(args.sets)
    except ConfigError as exc:
        parser.error(str(exc))


def add_config_options(parser: argparse.ArgumentParser) -> None:
    """Add --config, --set, --reference, --compensation and --duration."""
    parser.add_argument("--config", metavar="FILE", help="YAML parameter file (ROS params-file or nested form)")
    add_set_option(parser)
    parser.add_argument("--reference", metavar="NAME", help="reference.name: paper, sine, trapezoid, steps")
    parser.add_argument(
        "--compensation",
        metavar="MODE",
        help="compensation.mode: none, inverse_model, model_following, integral, lugre_feedforward",
    )
    parser.add_argument("--duration", metavar="S", type=float, help="reference.duration [s]")


def config_values(args: argparse.Namespace) -> dict[str, Value]:
    """Merge --config, --set and the shortcut options into validated dotted values."""
    try:
        values: dict[str, Value] = {}
        if getattr(args, "config", None):
            from_file = load_config_file(Path(args.config), refuse_node_sections=True)
            try:
                Config.from_values(from_file)  # cross-field checks of the file on its own, named by path
            except ConfigError as exc:
                msg = f"{args.config}: {exc}"
                raise ConfigError(msg) from None
            values.update(from_file)
        values.update(parse_set(getattr(args, "sets", []) or []))
        if getattr(args, "reference", None):
            values["reference.name"] = validate_value("reference.name", args.reference)
        if getattr(args, "compensation", None):
            values["compensation.mode"] = validate_value("compensation.mode", args.compensation)
        if getattr(args, "duration", None) is not None:
            values["reference.duration"] = validate_value("reference.duration", args.duration)
        # Cross-field checks (Fs >= Fc, ...) and a trial of the models before anything starts.
        check_numerics(Config.from_values(values))
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    return values


class Progress:
    """Single-line progress on stderr for long runs (silent when stderr is not a terminal unless forced)."""

    def __init__(self, label: str, enabled: bool | None = None) -> None:
        """Create a progress line titled ``label``."""
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def __call__(self, fraction: float) -> None:
        """Show the completed fraction (0..1)."""
        if self.enabled:
            sys.stderr.write(f"\r{self.label}: {100.0 * fraction:5.1f} %")
            if fraction >= 1.0:
                sys.stderr.write("\n")
            sys.stderr.flush()


def check_int(option: str, value: int | None, low: int, high: int) -> None:
    """Refuse an integer option outside [low, high] with one line (None: not given)."""
    if value is not None and not low <= value <= high:
        raise CliError(f"{option} {value}: out of range: expected {low} to {high}")


def check_seconds(option: str, value: float | None) -> None:
    """Refuse a time option that is not finite and > 0 s with one line (None: not given)."""
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise CliError(f"{option} {value!r}: out of range: expected a finite time > 0 s")


def writable_dir(path: Path, option: str) -> Path:
    """Create ``path`` (with parents) and prove a file can be written in it, before any work.

    Raises:
        CliError: One line naming the option, the path and why.
    """
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise CliError(f"{option} {path}: cannot write there: {exc.strerror or exc}") from None
    return path


def writable_file(path: Path, option: str) -> Path:
    """Prove ``path`` can be written (its directory created, the file not truncated), before any work.

    A file created for this is removed again.

    Raises:
        CliError: One line naming the option, the path and why.
    """
    existed = path.exists()
    try:
        if path.is_dir():
            raise IsADirectoryError(21, "is a directory")
        path.parent.mkdir(parents=True, exist_ok=True)  # as the final write does
        with path.open("a", encoding="utf-8"):
            pass
    except OSError as exc:
        raise CliError(f"{option} {path}: cannot write it: {exc.strerror or exc}") from None
    if not existed:
        os.unlink(path)
    return path

"""Say whether a virtual environment can run this checkout's `make` targets (used by the Makefile).

    .venv/bin/python -P tools/venv_check.py            # the whole check: exit 0 when healthy
    python3 tools/venv_check.py --interpreter-only     # only: is this interpreter new enough?

The whole check fails (exit 1, the reason on stderr) when the interpreter is older than the package
needs, a tool that `make test` runs is missing, or ``dc_servo_friction`` imports from somewhere other
than this checkout (an editable install of another clone). Run it with ``python -P`` so that the working
directory is not on ``sys.path`` and the check sees what the environment itself imports. The script
keeps to syntax an old interpreter can parse, so that it can report that the interpreter is too old.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from pathlib import Path

#: The oldest Python the package supports (pyproject's requires-python).
MIN_PYTHON = (3, 11)
#: What `make test` and `make demo` import from the environment.
TOOLS = ("pip", "pytest", "ruff", "mypy", "colcon_core", "rclpy")
CHECKOUT = Path(__file__).resolve().parent.parent
PACKAGE = "dc_servo_friction"


def problems(interpreter_only: bool) -> list[str]:
    """Return what is wrong with the running interpreter's environment (empty when it is healthy)."""
    if sys.version_info < MIN_PYTHON:
        wanted = ".".join(map(str, MIN_PYTHON))
        return [f"Python {sys.version.split()[0]} is older than {wanted}"]
    if interpreter_only:
        return []
    found = [f"{name} is not installed" for name in TOOLS if importlib.util.find_spec(name) is None]
    spec = importlib.util.find_spec(PACKAGE)
    if spec is None or spec.origin is None:
        found.append(f"{PACKAGE} is not installed")
    elif not os.path.samefile(os.path.dirname(spec.origin), CHECKOUT / PACKAGE):
        found.append(f"{PACKAGE} imports from {os.path.dirname(spec.origin)}, not from this checkout")
    return found


def main(argv: list[str] | None = None) -> int:
    """Print each problem on stderr; return 0 when there is none, else 1."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--interpreter-only", action="store_true", help="check only the interpreter's version")
    args = parser.parse_args(argv)
    found = problems(args.interpreter_only)
    for problem in found:
        print(f"venv_check: {problem}", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())

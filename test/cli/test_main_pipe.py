"""Every `dc-servo` command ends quietly when the reader of its stdout has gone (``dc-servo params | head``)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from dc_servo_friction.cli.main import EXIT_BROKEN_PIPE, SUBCOMMANDS

#: Commands whose own code prints: they end with the exit code of a process ended by SIGPIPE.
PRINTING = [["params"], ["simulate", "--compare", "none", "--duration", "0.5", "--quiet"]]
#: argparse's own output (help, version): argparse ignores the failed write and exits 0.
ARGPARSE = [["--help"], ["--version"], *([name, "--help"] for name, _ in SUBCOMMANDS)]


def _run_into_closed_pipe(args: list[str]) -> subprocess.CompletedProcess[bytes]:
    """Run `dc-servo ARGS` with stdout a pipe whose read end is closed before the command writes."""
    read_end, write_end = os.pipe()
    os.close(read_end)  # no reader left: the first write to stdout fails with EPIPE
    try:
        cmd = [sys.executable, "-m", "dc_servo_friction.cli.main", *args]
        return subprocess.run(cmd, stdout=write_end, stderr=subprocess.PIPE, timeout=120, check=False)
    finally:
        os.close(write_end)


@pytest.mark.parametrize(
    ("args", "code"),
    [*((a, EXIT_BROKEN_PIPE) for a in PRINTING), *((a, 0) for a in ARGPARSE)],
    ids=lambda v: " ".join(v) if isinstance(v, list) else str(v),
)
def test_command_exits_quietly_when_its_stdout_pipe_is_closed(args: list[str], code: int) -> None:
    done = _run_into_closed_pipe(args)
    assert done.stderr == b"", done.stderr.decode(errors="replace")
    assert done.returncode == code


def test_command_with_an_open_pipe_still_prints_everything() -> None:
    cmd = [sys.executable, "-m", "dc_servo_friction.cli.main", "params"]
    done = subprocess.run(cmd, capture_output=True, timeout=120, check=False)
    assert done.returncode == 0
    assert b"drive.R_A" in done.stdout

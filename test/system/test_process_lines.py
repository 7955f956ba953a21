"""The machine-readable lines a node prints once a second (dc_servo_friction.system.process.NodeProcess).

The reference prints ``progress <done>/<total>``, the real-time drive ``in_time <fraction>``: both stay in
the log, neither is echoed to the terminal or counted in a tail, and `dc-servo run` shows the last of each.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from dc_servo_friction.contract import IN_TIME_LINE
from dc_servo_friction.system.process import PROGRESS, NodeProcess

SCRIPT = f"""
print("{PROGRESS}1.5/3.0")
print("{IN_TIME_LINE}0.8125")
print("a node's own line")
print("{PROGRESS}2.0/3.0")
print("{IN_TIME_LINE}0.9731")
print("{IN_TIME_LINE}not-a-number")
"""


def test_the_last_progress_and_in_time_lines_are_read_and_kept_out_of_the_echo(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    proc = NodeProcess("drive", [sys.executable, "-c", SCRIPT], dict(os.environ), tmp_path / "drive.log", echo=True)
    assert proc.wait(30.0) == 0
    proc.finish()  # the reader thread has copied everything
    assert proc.progress == (2.0, 3.0)
    assert proc.in_time is None  # the last in_time line is not a number
    assert proc.tail(10).splitlines() == ["a node's own line"]
    echoed = capsys.readouterr().err
    assert "[drive] a node's own line" in echoed and PROGRESS not in echoed and IN_TIME_LINE not in echoed
    (tmp_path / "drive.log").write_text(f"{IN_TIME_LINE}0.9731\n")
    assert proc.in_time == 0.9731

"""Run a sweep: expand its points, skip the runs the table already holds, run the rest, append each row.

:func:`run_sweep` is what `dc-servo sweep`, the tests and the benchmarks call.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from dc_servo_friction.sweep.backends import Rows, default_workers, run_dask, run_inline, run_pool
from dc_servo_friction.sweep.spec import SweepSpec, expand
from dc_servo_friction.sweep.table import RunTable
from dc_servo_friction.sweep.tasks import ID_COLUMNS, tasks


@dataclass(frozen=True)
class SweepRun:
    """What one invocation did.

    Attributes:
        table: The table's path.
        total: Runs of the sweep (points x modes).
        skipped: Runs the table already held (not run again).
        ran: Runs done by this invocation.
        wall_time_s: Wall time of the runs of this invocation [s].
        backend: ``inline``, ``processes:N`` or ``dask:ADDRESS``.
    """

    table: Path
    total: int
    skipped: int
    ran: int
    wall_time_s: float
    backend: str

    @property
    def runs_per_min(self) -> float:
        """Throughput of this invocation [runs/min]."""
        return 60.0 * self.ran / self.wall_time_s if self.wall_time_s > 0 else math.nan


class ProgressLine:
    """``sweep: done/total runs, rate, ETA`` on a stream: rewritten in place on a terminal, every 5 s otherwise."""

    def __init__(self, total: int, skipped: int, stream: TextIO | None = None, enabled: bool = True) -> None:
        """Start the clock for ``total`` runs of which ``skipped`` are already done."""
        self.total, self.skipped, self.done = total, skipped, 0
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.tty = self.stream.isatty()
        self.start = self.last = time.monotonic()

    def text(self) -> str:
        """The current line."""
        elapsed = time.monotonic() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = self.total - self.skipped - self.done
        eta = f"{left / rate:.0f} s" if rate > 0 else "?"
        return (
            f"sweep: {self.skipped + self.done}/{self.total} runs ({self.skipped} skipped), "
            f"{60.0 * rate:.0f} runs/min, ETA {eta}"
        )

    def update(self, runs: int) -> None:
        """Count ``runs`` more finished runs and show the line if it is time."""
        self.done += runs
        now = time.monotonic()
        if self.enabled and (self.tty or now - self.last >= 5.0):
            self.stream.write(("\r" if self.tty else "") + self.text() + ("" if self.tty else "\n"))
            self.stream.flush()
            self.last = now

    def finish(self) -> None:
        """Show the final line."""
        if self.enabled:
            self.stream.write(("\r" if self.tty else "") + self.text() + "\n")
            self.stream.flush()


def run_sweep(
    spec: SweepSpec,
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    on_rows: Callable[[Rows], None] | None = None,
) -> SweepRun:
    """Run the runs of ``spec`` the table ``out`` does not hold yet; append each one's row when it is done.

    Args:
        spec: The sweep (:func:`~dc_servo_friction.sweep.spec.build`).
        out: The CSV table (created, or resumed).
        workers: Local processes (default: every core; 1 runs in this process). Ignored with ``scheduler``.
        scheduler: Address of a Dask scheduler (tcp://HOST:PORT) to run on instead.
        progress: Show the progress line on stderr.
        on_rows: Called with each task's rows after they are in the table.
    """
    points = expand(spec)
    table = RunTable(out)
    table.check_columns([*ID_COLUMNS, *spec.keys])
    todo = tasks(spec, points, table.done)
    total = len(points) * len(spec.modes)
    left = sum(len(t.runs) for t in todo)
    n = default_workers() if workers is None else workers
    stream: Iterator[Rows]
    if scheduler is not None:
        backend, stream = f"dask:{scheduler}", run_dask(todo, scheduler)
    elif n <= 1 or len(todo) <= 1:
        backend, stream = "inline", run_inline(todo)
    else:
        backend, stream = f"processes:{n}", run_pool(todo, n)
    line = ProgressLine(total, total - left, enabled=progress)
    start = time.perf_counter()
    ran = 0
    try:
        for rows in stream:
            table.append(rows)
            ran += len(rows)
            line.update(len(rows))
            if on_rows is not None:
                on_rows(rows)
    finally:
        table.sync()
    wall = time.perf_counter() - start
    line.finish()
    return SweepRun(out, total, total - left, ran, wall, backend)

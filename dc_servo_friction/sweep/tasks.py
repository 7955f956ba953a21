"""One task of a sweep (a point with every compared mode), batches of tasks, and the function every backend runs.

:func:`run_batch` is a plain top-level function of plain data, so a local process pool and a Dask
cluster run exactly the same code on the same arguments and return the same rows. Tasks travel in
batches (:func:`batches`): one message per batch instead of one per run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from dc_servo_friction.core.engine import simulate
from dc_servo_friction.core.schema import Value
from dc_servo_friction.sweep import plant
from dc_servo_friction.sweep.row import result_row
from dc_servo_friction.sweep.spec import Point, SweepSpec, run_id

#: The leading columns of every sweep row, before the swept keys and the run's metrics.
ID_COLUMNS: tuple[str, ...] = ("run_id", "point")

#: Most tasks in one batch: a killed sweep loses at most the batches in flight.
MAX_BATCH = 16

#: Batches per worker at least (when there are enough tasks), so the workers end close together.
BATCHES_PER_WORKER = 4


@dataclass(frozen=True)
class Task:
    """A point of the sweep and the runs still to do there: (run id, mode) pairs."""

    point: int
    swept: dict[str, Value]
    values: dict[str, Value]
    runs: tuple[tuple[str, str], ...]


def tasks(spec: SweepSpec, points: list[Point], done: set[str]) -> list[Task]:
    """The tasks of the runs not in ``done`` (run ids), one per point that has any left."""
    out = []
    for p in points:
        runs = tuple((rid, mode) for mode in spec.modes if (rid := run_id(p, mode)) not in done)
        if runs:
            out.append(Task(p.index, p.swept, p.values, runs))
    return out


def run_task(task: Task) -> list[dict[str, object]]:
    """Run every mode of one point; return one row per run (ids, swept values, metrics of `simulate --json`)."""
    base, friction = plant.build(task.values)
    rows = []
    for rid, mode in task.runs:
        cfg = replace(base, compensation=replace(base.compensation, mode=mode))
        result = simulate(cfg, plant_friction=friction)
        row: dict[str, object] = {"run_id": rid, "point": task.point, **task.swept}
        row.update(result_row(result, cfg.reference.name))
        row["diverged"] = not all(bool(np.isfinite(v).all()) for v in result.signals.values())
        rows.append(row)
    return rows


def batches(todo: Sequence[Task], workers: int) -> list[list[Task]]:
    """``todo`` in order, in batches: :data:`BATCHES_PER_WORKER` per worker or more, :data:`MAX_BATCH` tasks at most."""
    size = max(1, min(MAX_BATCH, len(todo) // (BATCHES_PER_WORKER * max(1, workers))))
    return [list(todo[j : j + size]) for j in range(0, len(todo), size)]


def run_batch(batch: Sequence[Task]) -> list[dict[str, object]]:
    """The rows of every task of ``batch`` (:func:`run_task`), in order."""
    return [row for task in batch for row in run_task(task)]

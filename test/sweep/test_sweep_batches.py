"""Batches of sweep tasks: the order and every task kept, sizes bounded, rows the same as task by task."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from dc_servo_friction.sweep.row import TIMING_COLUMNS
from dc_servo_friction.sweep.spec import build, expand
from dc_servo_friction.sweep.table import RunTable
from dc_servo_friction.sweep.tasks import BATCHES_PER_WORKER, MAX_BATCH, Task, batches, run_batch, run_task, tasks


def _tasks(n: int) -> list[Task]:
    spec = build([], ["friction.Fs=uniform:0.02:0.04"], n=n, seed=1, modes=["none"], base={"reference.duration": 0.05})
    return tasks(spec, expand(spec), set())


def test_batches_keep_every_task_in_order_with_bounded_sizes() -> None:
    todo = _tasks(200)
    cut = batches(todo, 2)
    assert [t for b in cut for t in b] == todo
    assert [len(b) for b in cut] == [MAX_BATCH] * 12 + [8]
    few = _tasks(10)
    cut = batches(few, 2)
    assert len(cut) >= min(len(few), BATCHES_PER_WORKER * 2)
    assert [len(b) for b in cut] == [1] * 10
    assert batches([], 2) == []
    assert [len(b) for b in batches(few, 1)] == [2] * 5


def test_a_batch_gives_the_rows_of_its_tasks_one_by_one() -> None:
    todo = _tasks(3)

    def untimed(rows: list[dict[str, object]]) -> list[dict[str, object]]:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]

    batch = untimed(run_batch(todo))
    assert len(batch) == 3
    assert batch == untimed([row for t in todo for row in run_task(t)])


def test_appended_rows_are_on_disk_before_the_sync(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    table = RunTable(path)
    table.append([{"run_id": "a", "x": 1.5}, {"run_id": "b", "x": 0.1}])
    # flushed at once: another reader (a resumed sweep) sees both rows
    assert RunTable(path).done == {"a", "b"}
    table.sync()
    assert path.read_text() == "run_id,x\na,1.5\nb,0.1\n"


def test_a_fresh_worker_loads_the_compiled_loop_in_its_initializer() -> None:
    code = (
        "from dc_servo_friction.core import compiled\n"
        "from dc_servo_friction.sweep.backends import _init_worker\n"
        "assert compiled.startup() is None\n"
        "_init_worker()\n"
        "print(compiled.startup() is not None)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert proc.stdout.strip() == "True"

"""Where the tasks of a sweep run: in this process, a local process pool, or an existing Dask cluster.

Each backend yields the rows of each task as soon as it is done (in completion order), so the caller
can append them to the table at once; rows do not depend on the backend (same function, same data).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

from dc_servo_friction.sweep.tasks import Task, run_task

Rows = list[dict[str, object]]

# Tiny matrix calls (the gain margins, the filter design) are many times slower when OpenBLAS spreads
# them over threads on a machine whose cores the workers already fill: one thread per worker.
_WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def default_workers() -> int:
    """Every core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_inline(tasks: Sequence[Task]) -> Iterator[Rows]:
    """Run the tasks one after the other in this process."""
    for task in tasks:
        yield run_task(task)


def run_pool(tasks: Sequence[Task], workers: int) -> Iterator[Rows]:
    """Run the tasks on ``workers`` fresh processes, at most ``2 * workers`` submitted at a time.

    Few tasks in flight keep a killed sweep's loss small; a stopped generator cancels the rest.
    """
    for name, value in _WORKER_ENV.items():
        os.environ.setdefault(name, value)  # spawned workers inherit it before they import numpy
    pending = list(reversed(tasks))
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        running: set[Future[Rows]] = set()
        try:
            while pending or running:
                while pending and len(running) < 2 * workers:
                    running.add(pool.submit(run_task, pending.pop()))
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    yield fut.result()
        finally:
            for fut in running:
                fut.cancel()


def run_dask(tasks: Sequence[Task], address: str) -> Iterator[Rows]:
    """Run the tasks on the Dask distributed cluster whose scheduler is at ``address`` (tcp://HOST:PORT)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        msg = "--scheduler needs Dask: pip install dc_servo_friction[cluster]"
        raise RuntimeError(msg) from None
    with Client(address, timeout="30s", set_as_default=False) as client:  # type: ignore[no-untyped-call]
        futures = client.map(run_task, list(tasks), pure=False)
        try:
            for fut in as_completed(futures, loop=client.loop):  # type: ignore[no-untyped-call]
                yield fut.result()
        finally:
            client.cancel(futures)

"""Where the tasks of a sweep run: in this process, a local process pool, or an existing Dask cluster.

Each backend yields the rows of each task, or of each batch of tasks (:func:`~.tasks.batches`), as
soon as it is done (in completion order), so the caller can append them to the table at once; rows
do not depend on the backend (same function, same data).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

from dc_servo_friction.sweep.tasks import Task, batches, run_batch, run_task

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


def _context() -> multiprocessing.context.BaseContext:
    # Forked workers start with what this process has loaded (modules, the compiled loop); spawned ones
    # (where fork does not exist) import everything again and inherit the environment set here.
    if "fork" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("fork")
    for name, value in _WORKER_ENV.items():
        os.environ.setdefault(name, value)
    return multiprocessing.get_context("spawn")


def _init_worker() -> None:
    """Load the compiled loop once per worker process (nothing to do in a forked one: the parent loaded it)."""
    from dc_servo_friction.core import compiled
    from dc_servo_friction.core.engine import default_backend, simulate
    from dc_servo_friction.core.params import Config

    if default_backend() == "compiled" and compiled.startup() is None:
        simulate(Config.from_values({"reference.duration": 0.01}))


def run_pool(tasks: Sequence[Task], workers: int) -> Iterator[Rows]:
    """Run the first task here (it loads the compiled loop), the rest in batches on ``workers`` processes forked then.

    At most ``2 * workers`` batches are submitted at a time, so a killed sweep loses few runs; a
    stopped generator cancels the rest.
    """
    if not tasks:
        return
    yield run_task(tasks[0])
    pending = list(reversed(batches(tasks[1:], workers)))
    with ProcessPoolExecutor(max_workers=workers, mp_context=_context(), initializer=_init_worker) as pool:
        running: set[Future[Rows]] = set()
        try:
            while pending or running:
                while pending and len(running) < 2 * workers:
                    running.add(pool.submit(run_batch, pending.pop()))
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
        futures = client.map(run_batch, batches(tasks, sum(client.nthreads().values())), pure=False)
        try:
            for fut in as_completed(futures, loop=client.loop):  # type: ignore[no-untyped-call]
                yield fut.result()
        finally:
            client.cancel(futures)

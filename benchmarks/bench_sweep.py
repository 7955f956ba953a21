"""Engine speed and sweep throughput: real-time factor per mode, compile and cached start-up, runs/min, Dask overhead.

Usage: ``python benchmarks/bench_sweep.py [--json FILE] [--markdown FILE] [--runs N] [--sweeps K]``

Wall-time figures of a shared machine: medians where repeated. The compile and the cached start-up are
measured in fresh processes with an empty, then the filled, ``NUMBA_CACHE_DIR``. Throughput is a
``dc-servo sweep`` of N paper-reference runs (friction.Fs sampled, the default mode) from a cold
start (worker processes included), K times per worker count (median).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dc_servo_friction.core.engine import simulate, with_overrides
from dc_servo_friction.core.names import COMPENSATION_MODES
from dc_servo_friction.core.params import Config
from dc_servo_friction.sweep.driver import SweepRun, run_sweep
from dc_servo_friction.sweep.spec import build

STARTUP_CODE = (
    "import json, time\n"
    "t0 = time.perf_counter()\n"
    "from dc_servo_friction.core.engine import simulate\n"
    "from dc_servo_friction.core.params import Config\n"
    "r = simulate(Config())\n"
    "print(json.dumps({**r.meta, 'process_s': time.perf_counter() - t0}))\n"
)


def realtime_factors(repeats: int) -> dict[str, dict[str, float]]:
    """Median real-time factor per mode on the paper reference, compiled; and the python backend once."""
    out: dict[str, dict[str, float]] = {}
    for mode in COMPENSATION_MODES:
        cfg = with_overrides(Config(), compensation={"mode": mode})
        rtfs = [simulate(cfg).realtime_factor for _ in range(repeats)]
        out[mode] = {"compiled": statistics.median(rtfs), "python": simulate(cfg, backend="python").realtime_factor}
    return out


def startup() -> dict[str, dict[str, float]]:
    """Compile (empty cache) and cached start-up of the compiled loop, each in a fresh process."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "OPENBLAS_NUM_THREADS": "1"}
        for label in ("compile", "cached"):
            proc = subprocess.run(
                [sys.executable, "-c", STARTUP_CODE], env=env, capture_output=True, text=True, check=True, timeout=600
            )
            meta = json.loads(proc.stdout.strip().splitlines()[-1])
            out[label] = {"jit_startup_s": meta["jit_startup_s"], "process_s": meta["process_s"]}
            assert meta["jit_cache_hit"] == (label == "cached"), meta
    return out


def sweep(runs: int, *, workers: int | None = None, scheduler: str | None = None) -> SweepRun:
    """A fresh sweep of ``runs`` paper-reference runs."""
    spec = build([], ["friction.Fs=uniform:0.02:0.04"], n=runs, seed=0, modes=[Config().compensation.mode], base={})
    with tempfile.TemporaryDirectory() as tmp:
        return run_sweep(spec, Path(tmp) / "s.csv", workers=workers, scheduler=scheduler, progress=False)


def dask_overhead(runs: int, pool_wall_s: float) -> dict[str, float]:
    """The same sweep on a 2-worker loopback LocalCluster: wall time and its excess over the pool per run."""
    from distributed import LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(
        host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:  # type: ignore[no-untyped-call]
        started = time.perf_counter() - t0
        result = sweep(runs, scheduler=cluster.scheduler_address)
    return {
        "cluster_start_s": started,
        "wall_time_s": result.wall_time_s,
        "runs_per_min": result.runs_per_min,
        "overhead_per_run_ms": 1e3 * (result.wall_time_s - pool_wall_s) / runs,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", help="write all numbers as JSON")
    parser.add_argument("--markdown", help="write the Markdown section to this file (default: stdout)")
    parser.add_argument("--runs", type=int, default=200, help="runs per throughput sweep (default 200)")
    parser.add_argument("--sweeps", type=int, default=3, help="sweeps per worker count (default 3, median)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per mode for the real-time factor (median)")
    args = parser.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    load = os.getloadavg()
    print("[bench_sweep] start-up ...", file=sys.stderr, flush=True)
    start = startup()
    print("[bench_sweep] real-time factor per mode ...", file=sys.stderr, flush=True)
    rtf = realtime_factors(args.repeats)
    print("[bench_sweep] sweeps ...", file=sys.stderr, flush=True)
    # Alternating 1 and 2 workers, so a burst of load from other jobs hits both alike.
    by_workers: dict[int, list[SweepRun]] = {1: [], 2: []}
    for _ in range(args.sweeps):
        for workers, runs in by_workers.items():
            runs.append(sweep(args.runs, workers=workers))
    rates = {w: [r.runs_per_min for r in runs] for w, runs in by_workers.items()}
    median_rate = {w: statistics.median(v) for w, v in rates.items()}
    pool_wall = statistics.median(r.wall_time_s for r in by_workers[2])
    dask = dask_overhead(args.runs, pool_wall)
    data = {
        "load_before": load,
        "startup": start,
        "realtime_factor": rtf,
        "sweep_runs": args.runs,
        "workers_1_runs_per_min": median_rate[1],
        "workers_2_runs_per_min": median_rate[2],
        "runs_per_min_each": rates,
        "dask": dask,
    }
    lines = [
        "| what | value |",
        "|---|---|",
        f"| compile of the engine loop (empty numba cache) | {start['compile']['jit_startup_s']:.1f} s |",
        f"| cached start-up (filled cache, fresh process) | {start['cached']['jit_startup_s']:.2f} s |",
    ]
    for mode, r in rtf.items():
        lines.append(
            f"| real-time factor, paper, {mode}: compiled (median of {args.repeats}) / python | "
            f"{r['compiled']:.0f}x / {r['python']:.0f}x |"
        )
    lines += [
        *(
            f"| sweep, {args.runs} paper runs, --workers {w}, median of {args.sweeps} | {median_rate[w]:.0f} runs/min "
            f"({', '.join(f'{x:.0f}' for x in v)}) |"
            for w, v in rates.items()
        ),
        f"| --workers 2 / --workers 1 (medians) | {median_rate[2] / median_rate[1]:.2f} |",
        f"| same sweep on a 2-worker LocalCluster (loopback) | {dask['runs_per_min']:.0f} runs/min, "
        f"{dask['overhead_per_run_ms']:+.1f} ms/run vs the pool, cluster start {dask['cluster_start_s']:.1f} s |",
    ]
    md = (
        "### 6. Compiled engine and sweep throughput\n\n`python benchmarks/bench_sweep.py"
        + (f" --runs {args.runs}" if args.runs != 200 else "")
        + (f" --sweeps {args.sweeps}" if args.sweeps != 3 else "")
        + f"` (load average before: {', '.join(f'{x:.1f}' for x in load)} on {os.cpu_count()} cores)\n\n"
        + "\n".join(lines)
        + "\n"
    )
    if args.markdown:
        Path(args.markdown).write_text(md, encoding="utf-8")
    else:
        print(md)
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())

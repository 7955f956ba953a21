"""Composed against processes, beside two bare rclpy ping-pong baselines, all in one run.

    .venv/bin/python benchmarks/bench_layout.py                      # the targets' durations (make bench)
    .venv/bin/python benchmarks/bench_layout.py --duration 20 --short 10
    .venv/bin/python benchmarks/bench_layout.py --table out/bench-layout.json   # the table of a saved run

Rows, one after the other in one run (the machine is shared: compare within a run):

* ping-pong baselines (benchmarks/pingpong.py, 1 kHz): two processes, and two nodes in one process,
  default scheduling; two processes under SCHED_FIFO ``--rt-priority``;
* ``dc-servo run --layout composed --timing realtime`` at 1 kHz, default scheduling, no root, recorder on,
  ``--duration`` s; the same beside a CPU hog; the same at 2 kHz (``--short`` s);
* ``dc-servo run --layout processes`` real time at 1 kHz, under SCHED_FIFO and with default scheduling;
* lock-step, both layouts (``--short`` s of simulated time).

Each `dc-servo run` runs in a domain of its own with ros_env(force_localhost=True); its figures come from
``dc-servo analyze --json`` of its bag: ``loop.in_time_fraction``, the state -> command latency, the
samples missing from the bag (the recorder's ``missing_samples``), skipped periods and, in lock-step, the
drive's periods per wall second. Before each row, the seconds a fixed pure-Python loop takes (the shared
machine's speed changes by about 3x within minutes). Prints a Markdown table and writes ``--json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from dc_servo_friction.rosenv import private_domain_id, ros_env

HERE = Path(__file__).resolve().parent
#: A busy loop beside the nodes (as bench_stop.py's).
HOG = "import time\nend = time.monotonic() + 600\nwhile time.monotonic() < end:\n    pass"


def python_speed_s() -> float:
    """Seconds a fixed pure-Python loop takes now: the machine's speed before a row (it varies, shared)."""
    started = time.perf_counter()
    total = 0
    for i in range(3_000_000):
        total += i
    return round(time.perf_counter() - started, 3)


def _env() -> dict[str, str]:
    return ros_env(domain_id=private_domain_id(), force_localhost=True)


def pingpong(layout: str, duration: float, rt_priority: int) -> dict[str, Any]:
    """One baseline run (benchmarks/pingpong.py): its JSON line."""
    cmd = [sys.executable, str(HERE / "pingpong.py"), "--layout", layout, "--duration", f"{duration:g}"]
    cmd += ["--rt-priority", str(rt_priority)]
    done = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=duration + 120, check=False)
    if done.returncode != 0:
        print(f"[bench_layout] pingpong.py exited {done.returncode}:\n{done.stderr[-3000:]}", file=sys.stderr)
        return {"error": f"pingpong.py exited {done.returncode}"}
    return dict(json.loads(done.stdout.splitlines()[-1]))


def servo_run(  # noqa: PLR0917 - the settings of one row
    tmp: Path, layout: str, timing: str, duration: float, rate: float, rt_priority: int, hog: bool
) -> dict[str, Any]:
    """One `dc-servo run` and the figures of its bag."""
    out = tmp / f"{layout}-{timing}-{rate:g}-{rt_priority}-{int(hog)}"
    cli = [sys.executable, "-m", "dc_servo_friction.cli.main"]
    cmd = [*cli, "run", "--layout", layout, "--timing", timing, "--duration", f"{duration:g}", "--out", str(out)]
    cmd += ["--quiet", "--rt-priority", str(rt_priority), "--set", f"control.rate_hz={rate:g}"]
    busy = subprocess.Popen([sys.executable, "-c", HOG]) if hog else None
    try:
        started = time.monotonic()
        done = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=duration * 5 + 180, check=False)
        wall = time.monotonic() - started
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    if done.returncode != 0:
        print(f"[bench_layout] dc-servo run exited {done.returncode}:\n{done.stderr[-3000:]}", file=sys.stderr)
        return {"error": f"dc-servo run exited {done.returncode}"}
    report = out / "analysis.json"
    subprocess.run(
        [*cli, "analyze", str(out / "bag"), "--json", str(report), "--quiet"], check=True, capture_output=True
    )
    bag = json.loads(report.read_text())["bags"][0]
    loop = bag["loop"]
    recorder: dict[str, Any] = next((v for k, v in loop["diagnostics"].items() if k.endswith("recorder")), {})
    return {
        "in_time_fraction": loop["in_time_fraction"],
        "latency_p50_ms": loop["latency_p50_ms"],
        "latency_p99_ms": loop["latency_p99_ms"],
        "missing_samples": int(recorder["missing_samples"]["last"]) if "missing_samples" in recorder else None,
        "skipped_periods": loop["skipped_periods"],
        "periods_per_s": loop["achieved_rate_hz"],
        "samples": bag["samples"],
        "rms_error_rad": bag["rms_error_rad"],
        "wall_s": round(wall, 1),
    }


def rows(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every row of the benchmark, measured one after the other."""
    d, s, p = args.duration, args.short, args.rt_priority
    plan: list[tuple[str, str, Any]] = [
        (
            "ping-pong, two processes, default scheduling",
            f"pingpong.py --layout processes --duration {s:g}",
            lambda: pingpong("processes", s, 0),
        ),
        (
            "ping-pong, two nodes in one process, default scheduling",
            f"pingpong.py --layout composed --duration {s:g}",
            lambda: pingpong("composed", s, 0),
        ),
        (
            f"ping-pong, two processes, SCHED_FIFO {p}",
            f"pingpong.py --layout processes --duration {s:g} --rt-priority {p}",
            lambda: pingpong("processes", s, p),
        ),
    ]
    with tempfile.TemporaryDirectory(prefix="bench-layout-") as name:
        tmp = Path(name)
        for label, layout, timing, dur, rate, prio, hog in (
            ("composed, default scheduling, 1 kHz", "composed", "realtime", d, 1000.0, 0, False),
            ("composed, default scheduling, 1 kHz, a CPU hog beside it", "composed", "realtime", d, 1000.0, 0, True),
            ("composed, default scheduling, 2 kHz", "composed", "realtime", s, 2000.0, 0, False),
            (f"processes, SCHED_FIFO {p}, 1 kHz", "processes", "realtime", d, 1000.0, p, False),
            ("processes, default scheduling, 1 kHz", "processes", "realtime", s, 1000.0, 0, False),
            ("composed, lock-step", "composed", "lockstep", s, 1000.0, 0, False),
            ("processes, lock-step", "processes", "lockstep", s, 1000.0, 0, False),
        ):
            cmd = f"dc-servo run --layout {layout} --timing {timing} --duration {dur:g} --set control.rate_hz={rate:g}"
            cmd += f" --rt-priority {prio}" if prio else ""
            cmd += " (and a CPU hog)" if hog else ""
            plan.append((label, cmd, lambda a=(layout, timing, dur, rate, prio, hog): servo_run(tmp, *a)))
        out = []
        for label, cmd, measure in plan:
            speed = python_speed_s()
            result = {**measure(), "python_loop_s": speed}
            print(f"[bench_layout] {label}: {result}", file=sys.stderr, flush=True)
            out.append({"label": label, "command": cmd, **result})
    return out


def _ms(v: Any) -> str:
    return "-" if v is None else f"{v:.2f}"


def table(results: list[dict[str, Any]]) -> str:
    """The Markdown table of the rows."""
    lines = [
        "| setting | command | in time | round trip / latency p50 / p99 [ms] | missing | lock-step periods / s "
        "| Python loop before [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if "error" in r:
            lines.append(f"| {r['label']} | `{r['command']}` | failed: {r['error']} | | | | |")
            continue
        speed = f"{r['python_loop_s']:.2f}" if "python_loop_s" in r else "-"
        lock = "lock-step" in r["label"]
        p50 = r.get("rtt_p50_ms", r.get("latency_p50_ms"))
        p99 = r.get("rtt_p99_ms", r.get("latency_p99_ms"))
        in_time = "-" if lock else f"{100 * r['in_time_fraction']:.2f} %"
        if "missed" in r:
            missing = f"{r['missed']} replies"
        else:
            missing = f"{r['missing_samples']} samples" + (f", {r['skipped_periods']} skipped" if not lock else "")
        rate = f"{r['periods_per_s']:.0f}" if lock else "-"
        lines.append(
            f"| {r['label']} | `{r['command']}` | {in_time} | {'-' if lock else _ms(p50) + ' / ' + _ms(p99)} | "
            f"{missing} | {rate} | {speed} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    """Measure every row, print the table, write --json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="the 1 kHz real-time runs [s] (default 60)")
    parser.add_argument("--short", type=float, default=20.0, help="baselines, 2 kHz, lock-step [s] (default 20)")
    parser.add_argument("--rt-priority", type=int, default=20, help="SCHED_FIFO priority of the priority rows")
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--table", type=Path, metavar="JSON", help="only print the table of saved results")
    args = parser.parse_args()
    if args.table:
        saved = json.loads(args.table.read_text())
        print(f"`{saved['command']}` (one run per row, one after the other):\n")
        print(table(saved["results"]))
        return 0
    results = rows(args)
    command = shlex.join(["benchmarks/bench_layout.py", *sys.argv[1:]])
    print(f"`{command}` (one run per row, one after the other):\n")
    print(table(results))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"command": command, "results": results}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

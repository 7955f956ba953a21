"""`make bench`: write BENCHMARKS.md (and the figures it references) from scratch.

Sections: offline tables (benchmarks/bench_offline.py), the paper's figures made by our own tools
(`dc-servo simulate --out` + `dc-servo analyze --plot`), the ROS system (benchmarks/bench_ros.py),
its shutdown under load (benchmarks/bench_stop.py), an oversized-message flood (benchmarks/bench_flood.py)
and live parameter sets (benchmarks/bench_params.py).
Each table is headed by the command that made it, the machine and the date. Takes several minutes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
FIGURES = ROOT / "docs" / "figures"


def rel(path: Path) -> str:
    """``path`` relative to the checkout: commands run from there, and what they print lands in BENCHMARKS.md."""
    return str(path.relative_to(ROOT))


def machine() -> str:
    """One line describing this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{os.cpu_count()} cores, {cpu}, Python {platform.python_version()}, {platform.system()} {platform.release()}"
    )


def run(cmd: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
    """Run a command from the repo root, echoing it; raise on failure."""
    print("[bench] $", " ".join(cmd), file=sys.stderr, flush=True)
    return subprocess.run(cmd, cwd=ROOT, check=True, text=True, capture_output=True, timeout=timeout)


def figures(python: str) -> str:
    """Make Fig. 2 / Fig. 3 style plots of the paper reference with our tools."""
    out = ROOT / "out" / "bench-figures"
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(FIGURES, ignore_errors=True)
    FIGURES.mkdir(parents=True, exist_ok=True)
    sim = [
        python,
        "-m",
        "dc_servo_friction.cli.main",
        "simulate",
        "--compare",
        "none,inverse_model",
        "--quiet",
        "--out",
        rel(out),
    ]
    run(sim, 600)
    ana = [
        python,
        "-m",
        "dc_servo_friction.cli.main",
        "analyze",
        rel(out / "paper_none"),
        rel(out / "paper_inverse_model"),
        "--plot",
        rel(FIGURES),
    ]
    res = run(ana, 600)
    pngs = sorted(p.name for p in FIGURES.glob("*.png"))
    body = "\n".join(f"![{name}](docs/figures/{name})" for name in pngs)
    return (
        "### Figures (paper reference, none vs the default compensation)\n\n"
        "`dc-servo simulate --compare none,inverse_model --out out/bench-figures && "
        "dc-servo analyze out/bench-figures/paper_none out/bench-figures/paper_inverse_model --plot docs/figures`\n\n"
        f"```\n{res.stdout.strip()}\n```\n\n{body}\n"
    )


def _bench_ros(python: str, extra: list[str], tag: str) -> dict[str, Any]:
    out = ROOT / "out" / f"bench-ros-{tag}.json"
    out.unlink(missing_ok=True)
    cmd = [python, "benchmarks/bench_ros.py", *extra, "--json", rel(out)]
    print("[bench] $", " ".join(cmd), file=sys.stderr, flush=True)
    # Exit 1 means a node exited non-zero: a result (its exit code is in the table), not a failed benchmark.
    res = subprocess.run(cmd, cwd=ROOT, check=False, text=True, capture_output=True, timeout=3600)
    if res.returncode not in (0, 1) or not out.exists():
        raise subprocess.CalledProcessError(res.returncode, cmd, res.stdout, res.stderr)
    return dict(json.loads(out.read_text(encoding="utf-8")))


def _median(values: list[float | None]) -> float | None:
    clean = [float(v) for v in values if v is not None]
    return statistics.median(clean) if clean else None


def ros_section(python: str, duration: float, repeats: int, rt_priority: int) -> str:
    """Section 4: real time (median of repeats, with and without real-time priority, with a CPU hog), lock-step."""
    cmd_rt = ["--duration", f"{duration:g}", "--lockstep-duration", "10"]
    lines = [
        "## 4. The ROS system (five processes: drive, model, controller, reference, recorder)",
        "",
        "Real time at 1 kHz. *In time* = the drive's tick found the command answering the previous sample "
        "(deadline: one period). Medians over the runs; each run's full table is below.",
        "",
        "| setting | command | commands in time | latency p50 / p99 / max [ms] | achieved rate [Hz] | "
        "drift [ms] | skipped periods | lock-step periods / s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    details: list[str] = []
    settings = [
        (f"SCHED_FIFO priority {rt_priority}", [*cmd_rt, "--rt-priority", str(rt_priority)], repeats),
        ("default scheduling", [*cmd_rt, "--skip-lockstep"], repeats),
    ]
    for label, extra, n in settings:
        docs = [_bench_ros(python, extra, f"{label[:8].replace(' ', '_')}-{i}") for i in range(n)]
        rts = [next((r for r in d["results"] if r["mode"] == "realtime"), None) for d in docs]
        lss = [next((r for r in d["results"] if r["mode"] == "lockstep"), None) for d in docs]
        rts_ok = [r for r in rts if r is not None]

        def med(key: str, sub: str | None = None, runs: list[dict[str, Any]] = rts_ok) -> str:
            vals = [(r[key].get(sub) if sub else r[key]) for r in runs]
            m = _median(vals)
            return "-" if m is None else f"{m:.4g}"

        frac = _median([r["in_time_fraction"] for r in rts_ok])
        ls = [r for r in lss if r is not None]
        lines.append(
            f"| {label} | `python benchmarks/bench_ros.py {' '.join(extra)}` (x{n}) | "
            f"{'-' if frac is None else f'{100 * frac:.2f} %'} | "
            f"{med('command_latency_ms', 'p50')} / {med('command_latency_ms', 'p99')} / "
            f"{med('command_latency_ms', 'max')} | {med('achieved_rate_hz')} | {med('drift_ms')} | "
            f"{med('skipped_periods')} | {med('lockstep_periods_per_wall_s', runs=ls) if ls else '-'} |"
        )
        for i, d in enumerate(docs):
            details.append(f"#### {label}, run {i + 1} (load before: {d.get('load_average_before')})\n")
            details.append(_table(d["results"]) + "\n")
    # Load test: the same real-time run with a bounded busy loop on the other core.
    hog = subprocess.Popen(
        [
            python,
            "-c",
            f"import time\nend = time.monotonic() + {duration + 40:g}\nwhile time.monotonic() < end:\n    pass",
        ]
    )
    try:
        doc = _bench_ros(python, [*cmd_rt, "--skip-lockstep", "--rt-priority", str(rt_priority)], "hog")
    finally:
        hog.kill()
        hog.wait()
    rt = next((r for r in doc["results"] if r["mode"] == "realtime"), None)
    if rt is not None:
        lat = rt["command_latency_ms"]
        lines.append(
            f"| with a CPU hog (busy loop), priority {rt_priority} | `python benchmarks/bench_ros.py "
            f"{' '.join(cmd_rt)} --skip-lockstep --rt-priority {rt_priority}` + busy loop (x1) | "
            f"{100 * rt['in_time_fraction']:.2f} % | {lat.get('p50')} / {lat.get('p99')} / {lat.get('max')} | "
            f"{rt['achieved_rate_hz']} | {rt['drift_ms']} | {rt['skipped_periods']} | - |"
        )
        details.append(f"#### with a CPU hog (load before: {doc.get('load_average_before')})\n")
        details.append(_table(doc["results"]) + "\n")
    lines += ["", "Targets: commands in time >= 99 %; lock-step >= 1000 periods per wall second.", ""]
    return "\n".join(lines + details)


#: Shutdown benchmark per order: (rounds, seconds of running before the SIGINT). All at once is a launch's
#: Ctrl-C, whose target is every node exiting 0 within 1 s in 300 rounds.
STOP_ROUNDS = {"sequential": (10, 6.0), "together": (300, 1.0)}


def stop_section(python: str, rounds: int | None, rt_priority: int) -> str:
    """Section 5: shutdown under load (benchmarks/bench_stop.py), one at a time and all at once.

    ``rounds`` replaces the rounds of :data:`STOP_ROUNDS` for both orders (None: as there).
    """
    lines = [
        "## 5. Shutdown under load\n",
        f"Rounds of the five nodes in real time at 1 kHz (SCHED_FIFO {rt_priority}) with a busy loop on the other "
        "core, run for `--run-s` seconds after the drive's loop started; then SIGINT one at a time as `dc-servo run` "
        "does, or to all five at once as a launch's Ctrl-C does (see `dc_servo_friction/system/stop.py` for why "
        "the order matters).\n",
        "| SIGINT | command | node exits | SIGINT to exit, median / max [s] | result |",
        "|---|---|---|---|---|",
    ]
    for order, (default_rounds, run_s) in STOP_ROUNDS.items():
        out = ROOT / "out" / f"bench-stop-{order}.json"
        n = default_rounds if rounds is None else rounds
        cmd = ["benchmarks/bench_stop.py", "--order", order, "--rounds", str(n), "--rt-priority", str(rt_priority)]
        cmd += ["--run-s", f"{run_s:g}"]
        print(f"[bench] $ {' '.join(cmd)}", file=sys.stderr)
        proc = subprocess.run([python, *cmd, "--json", rel(out)], cwd=ROOT, capture_output=True, text=True, check=False)
        if not out.exists():
            lines.append(f"| {order} | `{' '.join(cmd)}` | failed: {proc.stderr[-300:]!r} | | |")
            continue
        doc = json.loads(out.read_text())
        bad, idle = doc["not_zero_or_hung"], doc["rounds_not_started"]
        verdict = "every node exited 0" if bad == 0 else f"**{bad} not 0 or hung**"
        if idle:
            verdict += f"; **{idle} rounds never started**"
        lines.append(
            f"| {order} | `{' '.join(cmd)}` | {doc['node_exits']} | {doc['exit_s_median']} / {doc['exit_s_max']} "
            f"| {verdict} |"
        )
    return "\n".join(lines) + "\n"


def flood_section(python: str) -> str:
    """Section 6: oversized-message flood (benchmarks/bench_flood.py), the drive and the controller."""
    out = ROOT / "out" / "bench-flood.json"
    cmd = ["benchmarks/bench_flood.py"]
    print(f"[bench] $ {' '.join(cmd)}", file=sys.stderr)
    proc = subprocess.run([python, *cmd, "--json", rel(out)], cwd=ROOT, capture_output=True, text=True, check=False)
    lines = [
        "## 6. Oversized-message flood\n",
        "Each node alone in real time; its input flooded for 60 s with JointStates whose effort carries 8 MB, "
        "then 10 s without; resident memory (VmRSS) before, at its peak and after. Bound: at most 50 MiB of "
        f"growth. `{' '.join(cmd)}`{'' if proc.returncode == 0 else ' (**bound or exit code failed**)'}\n",
    ]
    if not out.exists():
        return "\n".join([*lines, f"failed: {proc.stderr[-300:]!r}"]) + "\n"
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_flood import table

    return "\n".join([*lines, str(table(json.loads(out.read_text())))]) + "\n"


def params_section(python: str, rt_priority: int) -> str:
    """Section 7: live parameter sets on the running loop (benchmarks/bench_params.py)."""
    outs = []
    for rate in (1000, 250):  # 1 kHz misses deadlines here without any set; 250 Hz does not
        cmd = ["benchmarks/bench_params.py", "--rate", str(rate), "--rt-priority", str(rt_priority)]
        outs.append(run([python, *cmd], 600).stdout)
    return (
        "## 7. Live parameter sets\n\n"
        "`ros2 param set` on the running controller, as a probe's parameter client sees it, and the drive's "
        "deadline misses in the windows with sets against as many quiet windows between them (see the "
        "benchmark's docstring).\n\n" + "\n".join(outs)
    )


#: The text above section 12's table.
CPU_INTRO = (
    "## 12. CPU per node per sample\n\n"
    "Each node's process CPU time per sample, the median over its diagnostics windows and then over 3 real-time "
    "`dc-servo run` of 10 s (SCHED_FIFO 20, recorder on; see the benchmark's docstring). At 1 kHz the five "
    "processes keep the 2 cores busy, so what one node saves the others spend (they poll and busy-wait longer): "
    "there the sum is the machine, not the work. At 250 Hz they do not, and the figures are the work per sample.\n\n"
)


def cpu_section(python: str) -> str:
    """Section 12: CPU per node per sample (benchmarks/bench_cpu.py) at 250 Hz and 1 kHz."""
    paths = []
    for rate in (250, 1000):
        path = ROOT / "out" / f"bench-cpu-{rate}.json"
        run([python, "benchmarks/bench_cpu.py", "--rate", str(rate), "--label", f"{rate} Hz", "--json", rel(path)], 900)
        paths.append(rel(path))
    out = run([python, "benchmarks/bench_cpu.py", "--table", *paths], 60).stdout
    return CPU_INTRO + "`benchmarks/bench_cpu.py --rate R` (3 runs of 10 s, medians) [us]:\n\n" + out


#: The text above section 13's table.
LAYOUT_INTRO = (
    "## 13. Composed and processes, beside the bare ping-pong baselines\n\n"
    "One run per row, one after the other in one run of the benchmark (see its docstring). In time: the share "
    "of the drive's periods whose command answered the previous sample (the ping-pong: replies before the next "
    "deadline); latency: drive/state -> drive/command (the ping-pong: the round trip); missing: samples absent "
    "from the bag (the ping-pong: pings without a reply). The composed rows run without root.\n\n"
)


def layout_section(python: str) -> str:
    """Section 13: composed vs processes vs the ping-pong baselines (benchmarks/bench_layout.py)."""
    path = ROOT / "out" / "bench-layout.json"
    out = run([python, "benchmarks/bench_layout.py", "--json", rel(path)], 1800).stdout
    return LAYOUT_INTRO + out


def _table(results: list[dict[str, Any]]) -> str:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_ros import table

    return str(table(results))


#: The first heading of the ROS sections in BENCHMARKS.md.
ROS_HEADING = "## 4. The ROS system"
#: The heading of bench_sweep.py's section.
SWEEP_HEADING = "### 6. Compiled engine and sweep throughput"


def _kept_section(path: Path, heading: str, until: str) -> str:
    """The text of the present ``path`` from ``heading`` to ``until``, said to come from an earlier full run."""
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    start = old.find(heading)
    if start < 0:
        return ""
    end = old.find(until, start)
    kept = old[start : end if end >= 0 else len(old)].rstrip()
    first, _, rest = kept.partition("\n")
    return f"{first}\n\n_Kept from an earlier full `make bench` (this one ran `--offline-only`)._\n{rest}\n"


def _kept_ros_sections(path: Path) -> str:
    """The ROS sections (4-7 and 12) of the present BENCHMARKS.md."""
    return _kept_section(path, ROS_HEADING, "\n_Total time of `make bench`")


def main(argv: list[str] | None = None) -> int:
    """Write BENCHMARKS.md."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ros-duration", type=float, default=30.0, help="seconds per real-time ROS run (default 30)")
    parser.add_argument("--repeats", type=int, default=3, help="real-time runs per setting (default 3, median)")
    parser.add_argument("--rt-priority", type=int, default=20, help="SCHED_FIFO priority of the first setting")
    parser.add_argument("--skip-ros", action="store_true", help="offline sections only")
    parser.add_argument(
        "--offline-only",
        action="store_true",
        help="rewrite the offline sections and keep the ROS sections of the present BENCHMARKS.md",
    )
    parser.add_argument(
        "--stop-rounds", type=int, default=None, help="shutdown rounds (default: 10 one at a time, 300 all at once)"
    )
    args = parser.parse_args(argv)
    python = sys.executable
    started = time.perf_counter()
    header = (
        "# Benchmarks\n\n"
        f"Written by `make bench` (`python benchmarks/run_all.py`) on {dt.date.today().isoformat()}; "
        f"machine: {machine()}. The machine is shared and noisy: wall-time figures are medians of one run of "
        "this script; offline and lock-step error figures are deterministic.\n"
    )
    parts = [header]
    md = ROOT / "out" / "bench-offline.md"
    md.parent.mkdir(parents=True, exist_ok=True)
    run(
        [
            python,
            "benchmarks/bench_offline.py",
            "--markdown",
            rel(md),
            "--json",
            rel(ROOT / "out" / "bench-offline.json"),
            *(["--workers", "1"] if args.offline_only else []),
        ],
        3600,
    )
    parts.append("## Offline engine\n\n" + md.read_text(encoding="utf-8"))
    sweep_md = ROOT / "out" / "bench-sweep.md"
    if args.offline_only:  # its throughput runs two workers: keep the earlier section
        sweep_md.write_text(_kept_section(ROOT / "BENCHMARKS.md", SWEEP_HEADING, "\n### Figures"), encoding="utf-8")
    else:
        run(
            [
                python,
                "benchmarks/bench_sweep.py",
                "--markdown",
                str(sweep_md),
                "--json",
                str(ROOT / "out" / "bench-sweep.json"),
            ],
            1800,
        )
    parts.append(sweep_md.read_text(encoding="utf-8"))
    parts.append(figures(python))
    if args.offline_only:
        parts.append(_kept_ros_sections(ROOT / "BENCHMARKS.md"))
    elif not args.skip_ros:
        parts.append(ros_section(python, args.ros_duration, args.repeats, args.rt_priority))
        parts.append(stop_section(python, args.stop_rounds, args.rt_priority))
        parts.append(flood_section(python))
        parts.append(params_section(python, args.rt_priority))
        parts.append(cpu_section(python))
        parts.append(layout_section(python))
    parts.append(f"\n_Total time of `make bench`: {time.perf_counter() - started:.0f} s._\n")
    (ROOT / "BENCHMARKS.md").write_text("\n".join(parts), encoding="utf-8")
    print("[bench] wrote BENCHMARKS.md", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""CPU per node per sample: the five processes of a real-time `dc-servo run`, from their diagnostics.

    .venv/bin/python benchmarks/bench_cpu.py                         # 3 runs of 10 s at 1 kHz, SCHED_FIFO 20
    .venv/bin/python benchmarks/bench_cpu.py --runs 1 --duration 5 --label "before" --pythonpath DIR
    .venv/bin/python benchmarks/bench_cpu.py --table out/a.json out/b.json   # one table of saved results

Each run is ``dc-servo run --layout processes --timing realtime --duration D --rt-priority P`` (recorder
on) in a domain of its own with ros_env(force_localhost=True); then ``dc-servo analyze --json`` reads its
bag. Every node publishes its process's CPU time per sample of each diagnostics window (``cpu_us_per_sample``, from
``time.process_time_ns``: the node's Python and its middleware threads); analyze takes each node's
median over its windows (``loop.cpu_us_per_sample``). The recorder's samples are the messages it
records (six per period), the others' their samples. Reported: per node the median over the runs
[us], their sum with the recorder's per period, and the in-time fraction. ``--pythonpath DIR`` puts
DIR first on the run's PYTHONPATH (the nodes of another commit, exported there), ``--label`` names
the row.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from dc_servo_friction.rosenv import private_domain_id, ros_env

NODES = ("drive", "controller", "model", "reference", "recorder")
#: Messages the recorder records per period (drive/state, drive/friction, drive/command,
#: controller/compensation, model/state, model/command, reference: the reference's one every period too).
RECORDED_PER_PERIOD = 7


def one_run(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """One `dc-servo run` and its analysis: CPU per node [us per sample] and the in-time fraction."""
    env = ros_env(domain_id=private_domain_id(), force_localhost=True)
    if args.pythonpath:
        env["PYTHONPATH"] = os.pathsep.join([str(args.pythonpath), *filter(None, [env.get("PYTHONPATH")])])
    cli = [sys.executable, "-m", "dc_servo_friction.cli.main"]
    run = [*cli, "run", "--layout", "processes", "--timing", "realtime", "--duration", f"{args.duration:g}"]
    run += ["--out", str(out), "--quiet"]
    run += ["--rt-priority", str(args.rt_priority), "--set", f"control.rate_hz={args.rate:g}"]
    done = subprocess.run(run, env=env, capture_output=True, text=True, timeout=300, check=False)
    if done.returncode != 0:
        msg = f"dc-servo run exited {done.returncode}: {done.stderr[-2000:]}"
        raise RuntimeError(msg)
    report = out / "analysis.json"
    subprocess.run([*cli, "analyze", str(out / "bag"), "--json", str(report)], check=True, capture_output=True)
    data = json.loads(report.read_text())
    bag = data["bags"][0] if "bags" in data else data
    loop = bag["loop"]
    cpu = {name.rsplit("/", 1)[-1]: us for name, us in loop["cpu_us_per_sample"].items()}
    return {"cpu_us_per_sample": cpu, "in_time_fraction": loop["in_time_fraction"]}


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Median over the runs of each node's figure, the per-period sum and the in-time fraction."""
    per_node = {n: statistics.median(r["cpu_us_per_sample"][n] for r in runs) for n in NODES}
    per_period = sum(v for n, v in per_node.items() if n != "recorder") + RECORDED_PER_PERIOD * per_node["recorder"]
    return {
        "cpu_us_per_sample": per_node,
        "cpu_us_per_period": per_period,
        "in_time_fraction": statistics.median(r["in_time_fraction"] for r in runs),
        "runs": runs,
    }


def table(rows: list[tuple[str, dict[str, Any]]]) -> str:
    """One Markdown table, a row per labelled result."""
    head = "| nodes | " + " | ".join(NODES[:-1]) + " | recorder (per message) | all, per period | in time |"
    lines = [head, "|" + "---|" * (len(NODES) + 3)]
    for label, r in rows:
        cpu = r["cpu_us_per_sample"]
        cells = " | ".join(f"{cpu[n]:.0f}" for n in NODES)
        lines.append(f"| {label} | {cells} | {r['cpu_us_per_period']:.0f} | {100 * r['in_time_fraction']:.1f} % |")
    return "\n".join(lines) + "\n"


def main() -> int:
    """Run, print the table (and JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs (default 3)")
    parser.add_argument("--duration", type=float, default=10.0, help="reference duration of each run [s]")
    parser.add_argument("--rate", type=float, default=1000.0, help="control.rate_hz (default 1000)")
    parser.add_argument("--rt-priority", type=int, default=20, help="SCHED_FIFO priority (0: none)")
    parser.add_argument("--pythonpath", type=Path, help="first on the run's PYTHONPATH (another commit's code)")
    parser.add_argument("--label", default="this commit", help="the row's name")
    parser.add_argument("--json", type=Path, help="write the result here")
    parser.add_argument("--table", type=Path, nargs="+", metavar="JSON", help="only print one table of these results")
    args = parser.parse_args()
    if args.table:
        results = [json.loads(path.read_text()) for path in args.table]
        print(table([(r["label"], r) for r in results]))
        return 0
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench-cpu-") as tmp:
        for i in range(args.runs):
            runs.append(one_run(args, Path(tmp) / f"run{i}"))
            print(f"[bench_cpu] run {i + 1}/{args.runs}: {runs[-1]}", file=sys.stderr)
    result = summarise(runs)
    command = shlex.join(["benchmarks/bench_cpu.py", *sys.argv[1:]])
    print(f"`{command.strip()}` ({args.runs} runs of {args.duration:g} s at {args.rate:g} Hz, medians):\n")
    print(table([(args.label, result)]))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        meta = {"label": args.label, "command": command.strip(), "rate_hz": args.rate, "duration_s": args.duration}
        args.json.write_text(json.dumps({**meta, **result}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

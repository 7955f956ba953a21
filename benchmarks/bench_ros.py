"""Benchmark of the ROS system: five node processes, real time at 1 kHz and lock-step throughput.

    .venv/bin/python benchmarks/bench_ros.py                 # 60 s real time + 10 s (sim) lock-step
    .venv/bin/python benchmarks/bench_ros.py --quick         # 10 s real time + 5 s lock-step (make bench)
    .venv/bin/python benchmarks/bench_ros.py --duration 600  # soak: RSS growth per node

Real time (all five processes: recorder, model, controller, reference, drive):
* in time: fraction of the drive's ticks whose command (answering the previous sample) had arrived
  by the deadline (target >= 99 %); misses, safe-state ticks and skipped periods;
* command latency (drive: publish of sample k -> arrival of the command answering k) p50/p99/max;
* achieved rate (published samples per wall second) and drift (wall time elapsed minus sample
  time elapsed at the end of the run);
Lock-step: periods per wall second (target >= 1000).
Per node: peak RSS (VmHWM) and CPU (% of one core) from /proc; RSS growth over the run.

Every process runs with ros_env(force_localhost=True) in a domain of its own. Prints a markdown
table and a JSON blob (``--json FILE`` also writes it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from dc_servo_friction.cli.common import add_set_option, set_overrides
from dc_servo_friction.contract import timing_report_in
from dc_servo_friction.core.timing import in_time_fraction
from dc_servo_friction.launching import lockstep_peers
from dc_servo_friction.rosenv import pick_domain_id, ros_env
from dc_servo_friction.system.plan import NODES, STOP_ORDER, add_rt_priority, node_command, params_document
from dc_servo_friction.system.stop import stop_in_order

CLK_TCK = os.sysconf("SC_CLK_TCK")


def _proc_stats(pid: int) -> dict[str, float]:
    out: dict[str, float] = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(("VmHWM:", "VmRSS:")):
                out[line.split(":")[0]] = float(line.split()[1]) / 1024.0  # MiB
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        out["cpu_s"] = (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, IndexError, ValueError):
        pass
    return out


def _timing_json(log: Path) -> dict[str, Any]:
    return timing_report_in(log.read_text(errors="replace")) or {}


def run_system(  # noqa: PLR0917 - the benchmark's few knobs
    mode: str,
    duration_s: float,
    tmp: Path,
    recorder: bool,
    rt_priority: int = 0,
    rate_hz: float = 1000.0,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the five (or four) nodes for one reference of ``duration_s``; return the measurements."""
    names = [n for n in NODES if recorder or n != "recorder"]
    values = {
        **(overrides or {}),
        "timing.mode": mode,
        "reference.duration": duration_s,
        "timing.wait_subscribers": 1 if recorder else 0,
        "control.rate_hz": rate_hz,
    }
    drive = {"timing.drive_state_subscribers": 4 if recorder else 3, "timing.lockstep_peers": lockstep_peers(names)}
    per_node: dict[str, dict[str, Any]] = {"drive": drive}
    if recorder:
        per_node["recorder"] = {"recorder.output": str(tmp / f"bag-{mode}"), "recorder.storage": "mcap"}
    if mode == "realtime":  # lock-step with priority would only outrun the recorder (docs/timing.md)
        add_rt_priority(per_node, rt_priority)
    params = tmp / f"params-{mode}.yaml"
    params.write_text(yaml.safe_dump(params_document(values, per_node), sort_keys=False))
    env = ros_env(domain_id=pick_domain_id(salt=hash(mode) % 50), force_localhost=True)
    env["PYTHONUNBUFFERED"] = "1"
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Path] = {}
    started = time.monotonic()
    for n in names:
        logs[n] = tmp / f"{mode}-{n}.log"
        procs[n] = subprocess.Popen(
            [*node_command(n), "--ros-args", "--params-file", str(params)],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=logs[n].open("wb"),
            stderr=subprocess.STDOUT,
        )
    rss_first: dict[str, float] = {}
    stats: dict[str, dict[str, float]] = {}
    deadline = started + 120.0 + 3.0 * duration_s
    while procs["reference"].poll() is None:
        if time.monotonic() > deadline or any(p.poll() is not None for n, p in procs.items() if n != "reference"):
            break
        time.sleep(0.5)
        for n, p in procs.items():  # the latest figures of each process (the reference exits by itself)
            if p.poll() is None:
                stats[n] = {**stats.get(n, {}), **_proc_stats(p.pid)}
        now = time.monotonic()
        if not rss_first and now - started > 10.0:  # after start-up (imports, discovery)
            rss_first = {n: _proc_stats(p.pid).get("VmRSS", float("nan")) for n, p in procs.items()}
    wall = time.monotonic() - started
    for n, p in procs.items():
        if p.poll() is None:
            stats[n] = {**stats.get(n, {}), **_proc_stats(p.pid)}
    # One at a time, the recorder last, as `dc-servo run` stops them (dc_servo_friction.system.stop).
    stop_in_order([procs[n] for n in STOP_ORDER if n in procs], grace_s=20.0)
    for p in procs.values():
        p.wait()
    codes = {n: p.returncode for n, p in procs.items()}
    reports = {n: _timing_json(logs[n]) for n in names}
    # The logs live in a temporary directory: keep the end of every failed node's log in the result.
    failed_logs = {n: logs[n].read_text(errors="replace").splitlines()[-40:] for n in names if codes[n] != 0}
    nodes = {}
    for n in names:
        s = stats.get(n, {})
        growth = None
        if rss_first.get(n):  # the reference exits by itself: its last figure is from just before
            growth = round(100.0 * (s.get("VmRSS", 0) / rss_first[n] - 1.0), 1)
        nodes[n] = {
            "peak_rss_mib": round(s.get("VmHWM", float("nan")), 1),
            "rss_growth_pct": growth,
            "cpu_pct_of_core": round(100.0 * s.get("cpu_s", 0.0) / wall, 1),
            "exit_code": codes[n],
        }
    d = reports.get("drive", {})
    c = d.get("counters", {})
    in_time = in_time_fraction(c)
    lat = d.get("command_latency_s", {})
    res: dict[str, Any] = {
        "mode": mode,
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "wall_s": round(wall, 2),
        "drive_samples": d.get("samples"),
        "drive_loop_wall_s": d.get("wall_s"),
        "nodes": nodes,
        "exit_codes": codes,
    }
    if failed_logs:
        res["failed_logs"] = failed_logs
    rec = reports.get("recorder", {})
    if rec:
        drive_state = int(rec.get("received /drive/state", 0))
        res["recorder"] = {
            "drive_state_received": drive_state,
            "drive_state_received_pct": round(100.0 * drive_state / d["samples"], 2) if d.get("samples") else None,
            "written": int(rec.get("written_messages", 0)),
            "missing_samples": int(rec.get("missing_samples", 0)),
            "drive_state_missing": int(rec.get("missing /drive/state", 0)),
            "dropped": int(rec.get("dropped_messages", 0)),
            "max_queue": int(rec.get("max_queue_length", 0)),
        }
    # Samples the followers shed (published never; the recorder counts them as missing).
    res["follower_skipped_samples"] = {
        n: int(reports.get(n, {}).get("counters", {}).get("skipped_samples", 0)) for n in ("model", "reference")
    }
    if mode == "realtime":
        res.update(
            in_time_fraction=round(in_time, 5) if math.isfinite(in_time) else None,
            deadline_misses=c.get("deadline_misses"),
            safe_state_ticks=c.get("ticks_safe"),
            skipped_periods=c.get("skipped_periods"),
            command_latency_ms={k: round(lat[k] * 1e3, 3) for k in ("p50", "p99", "max") if k in lat},
            jitter_ms={k: round(v * 1e3, 3) for k, v in d.get("jitter_s", {}).items() if k != "n"},
            achieved_rate_hz=round((d.get("samples", 0) - c.get("skipped_periods", 0)) / d["wall_s"], 1)
            if d.get("wall_s")
            else None,
            drift_ms=d.get("drift_ms"),
        )
    else:
        res["lockstep_periods_per_wall_s"] = round(d["samples"] / d["wall_s"], 1) if d.get("wall_s") else None
    return res


def table(results: list[dict[str, Any]]) -> str:
    """Markdown table of the figures."""
    rt = next((r for r in results if r["mode"] == "realtime"), None)
    ls = next((r for r in results if r["mode"] == "lockstep"), None)
    lines = ["| figure | value | target |", "| --- | --- | --- |"]
    if rt:
        lat = rt["command_latency_ms"]
        frac = rt["in_time_fraction"]
        lines += [
            f"| real time: run | {rt['duration_s']:g} s at {rt.get('rate_hz', 1000.0):g} Hz, "
            f"{len(rt['nodes'])} processes | |",
            f"| commands in time | {100 * frac:.2f} % | >= 99 % |" if frac is not None else "| in time | - | |",
            f"| deadline misses / safe-state ticks / skipped periods | {rt['deadline_misses']} / "
            f"{rt['safe_state_ticks']} / {rt['skipped_periods']} | |",
            f"| command latency p50 / p99 / max | {lat.get('p50')} / {lat.get('p99')} / {lat.get('max')} ms | < 1 ms |",
            f"| tick jitter p50 / p99 / max | {rt['jitter_ms'].get('p50')} / {rt['jitter_ms'].get('p99')} / "
            f"{rt['jitter_ms'].get('max')} ms | |",
            f"| achieved rate | {rt['achieved_rate_hz']} Hz | {rt.get('rate_hz', 1000.0):g} Hz |",
            f"| drift (wall - sample time at the end) | {rt['drift_ms']} ms | < 1 period |",
        ]
    if ls:
        lines.append(f"| lock-step periods per wall second | {ls['lockstep_periods_per_wall_s']} | >= 1000 |")
    for r in results:
        rec = r.get("recorder")
        if rec:
            lines.append(
                f"| {r['mode']} recorder: drive/state samples received / written / missing samples, all topics "
                f"(counted) / dropped (queue) / max queue | {rec['drive_state_received_pct']} % / {rec['written']} / "
                f"{rec['missing_samples']} / {rec['dropped']} / {rec['max_queue']} | 100 %, 0 uncounted |"
            )
        shed = r.get("follower_skipped_samples")
        if shed and any(shed.values()):
            lines.append(
                f"| {r['mode']} samples shed by the overloaded followers (never published, counted) | "
                f"model {shed.get('model', 0)}, reference {shed.get('reference', 0)} | 0 |"
            )
    for r in results:
        for n, s in r["nodes"].items():
            growth = "" if s["rss_growth_pct"] is None else f", RSS growth {s['rss_growth_pct']} %"
            lines.append(
                f"| {r['mode']} {n}: peak RSS, CPU | {s['peak_rss_mib']} MiB, {s['cpu_pct_of_core']} % of a core"
                f"{growth} (exit {s['exit_code']}) | |"
            )
    return "\n".join(lines)


def main() -> int:
    """Run the benchmark and print the table and the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--duration", type=float, default=60.0, help="real-time run length [s] (default 60)")
    parser.add_argument("--lockstep-duration", type=float, default=10.0, help="lock-step sim time [s] (default 10)")
    parser.add_argument("--quick", action="store_true", help="10 s real time, 5 s lock-step")
    parser.add_argument("--no-recorder", action="store_true", help="four processes (no bag)")
    parser.add_argument("--skip-lockstep", action="store_true")
    parser.add_argument("--skip-realtime", action="store_true")
    parser.add_argument("--rt-priority", type=int, default=0, metavar="P", help="SCHED_FIFO priority (0: off)")
    parser.add_argument("--rate-hz", type=float, default=1000.0, help="control.rate_hz (default 1000)")
    add_set_option(parser, "timing.busy_wait=0 (every node)")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args()
    overrides = set_overrides(parser, args)
    if args.quick:
        args.duration, args.lockstep_duration = 10.0, 5.0
    recorder = not args.no_recorder
    results = []
    with tempfile.TemporaryDirectory(prefix="bench_ros_") as tmpdir:
        tmp = Path(tmpdir)
        load = os.getloadavg()
        if not args.skip_realtime:
            print(f"real time: {args.duration:g} s ...", file=sys.stderr)
            results.append(
                run_system("realtime", args.duration, tmp, recorder, args.rt_priority, args.rate_hz, overrides)
            )
        if not args.skip_lockstep:
            print(f"lock-step: {args.lockstep_duration:g} s of sample time ...", file=sys.stderr)
            results.append(
                run_system("lockstep", args.lockstep_duration, tmp, recorder, args.rt_priority, args.rate_hz, overrides)
            )
    print(table(results))
    doc = {
        "command": " ".join(sys.argv),
        "rt_priority": args.rt_priority,
        "overrides": overrides,
        "load_average_before": [round(x, 2) for x in load],
        "cpus": os.cpu_count(),
        "results": results,
    }
    text = json.dumps(doc, indent=2)
    print("\n```json\n" + text + "\n```")
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0 if all(c == 0 for r in results for c in r["exit_codes"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())

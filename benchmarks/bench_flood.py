"""Oversized-message flood: a real-time node's resident memory while its input is flooded, and after.

    .venv/bin/python benchmarks/bench_flood.py                       # drive and controller, 60 s each
    .venv/bin/python benchmarks/bench_flood.py --node drive --duration 20 --after 5

For each node (``drive``: its input ``drive/command``; ``controller``: ``drive/state``): the node
alone in real time in a domain of its own; once it runs, its RSS (VmRSS) is sampled for 2 s
(before), then a probe publishes JointStates with 8 MB effort arrays
(:mod:`dc_servo_friction.system.flood`) on the input as fast as it can for ``--duration`` s
(peak), then nothing for ``--after`` s (after). Reported: RSS before, peak, after, the growths,
messages published and the node's rejected-message counters (diagnostics), and its exit code at
SIGINT. Exit status 0 if every node kept running, exited 0, and grew at most ``--bound`` MiB at
its peak. Every process runs with ros_env(force_localhost=True).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.rosenv import ros_env
from dc_servo_friction.system import NodeProcess, Probe
from dc_servo_friction.system.flood import OVERSIZED_VALUES, Flood, rss_mib
from dc_servo_friction.system.plan import node_command, ros_args
from dc_servo_friction.system.probe import DIAGNOSTICS_DEPTH

#: The input each node's flood goes to.
INPUTS = {"drive": "drive/command", "controller": "drive/state"}
#: Growth of the resident memory [MiB] a flood may cause at most.
BOUND_MIB = 50.0
START_S = 120.0


def _params(node: str) -> dict[str, Any]:
    params: dict[str, Any] = {"timing.mode": "realtime"}
    if node == "drive":
        params["timing.drive_state_subscribers"] = 0  # nobody listens: the flood is its only peer
    return params


def flood_node(node: str, duration_s: float, after_s: float, values: int, tmp: Path) -> dict[str, Any]:
    """Flood one node's input; return its measurements."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    env = ros_env(force_localhost=True)
    env["PYTHONUNBUFFERED"] = "1"
    domain = int(env["ROS_DOMAIN_ID"])
    topic = INPUTS[node]
    proc = NodeProcess(node, [*node_command(node), *ros_args(_params(node))], env, tmp / f"{node}.log")
    probe = Probe(domain, name="flood_probe")
    out: dict[str, Any] = {"node": node, "topic": topic, "message_mb": round(8 * values / 1e6, 3)}
    try:
        probe.record("diagnostics", DiagnosticArray, depth=DIAGNOSTICS_DEPTH)
        if node == "controller":
            probe.record("drive/command", JointState)  # the controller starts once its command has a reader
        flood = Flood(probe, topic, values)
        flood.wait_matched(START_S)
        if node == "drive":
            probe.wait_for(lambda: DRIVE_STARTED in proc.log_path.read_text(errors="replace"), START_S, "the drive")
        probe.wait_for(lambda: bool(probe.diagnostics_of(node)), START_S, f"the {node}'s diagnostics")
        before = []
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            probe.spin_for(0.2)
            before.append(rss_mib(proc.pid))
        rss_before = statistics.median(before)
        during: list[float] = []
        t0 = time.monotonic()
        flood.run(duration_s, lambda: during.append(rss_mib(proc.pid)))
        flood_s = time.monotonic() - t0
        flood.close()
        probe.spin_for(after_s)
        rss_after = rss_mib(proc.pid)
        alive = proc.poll() is None
        last = probe.diagnostics_of(node)[-1]
        peak = max([rss_before, *during])
        out |= {
            "flood_s": round(flood_s, 1),
            "published": flood.published,
            "rejected": int(last.get("rejected_messages", "0")),
            "rejected_length": int(last.get(f"{topic}: length", "0")),
            "rss_before_mib": round(rss_before, 1),
            "rss_peak_mib": round(peak, 1),
            "rss_after_mib": round(rss_after, 1),
            "growth_peak_mib": round(peak - rss_before, 1),
            "growth_after_mib": round(rss_after - rss_before, 1),
            "alive": alive,
        }
    finally:
        probe.close()
        out["exit_code"] = proc.stop(timeout=30.0)
    return out


def table(rows: list[dict[str, Any]]) -> str:
    """A markdown table of the measurements."""
    head = (
        "| node (input) | message | flood | published | rejected (length) | RSS before | peak | after | "
        "growth peak / after | exit |\n|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['node']} ({r['topic']}) | {r['message_mb']:g} MB | {r['flood_s']:g} s | {r['published']} | "
            f"{r['rejected']} ({r['rejected_length']}) | {r['rss_before_mib']:g} MiB | {r['rss_peak_mib']:g} MiB | "
            f"{r['rss_after_mib']:g} MiB | {r['growth_peak_mib']:+g} / {r['growth_after_mib']:+g} MiB | "
            f"{r['exit_code']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Flood the chosen nodes one after the other; print the table (and ``--json``); 1 if a bound failed."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--node", choices=sorted(INPUTS), action="append", help="node to flood (default: both)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of flood per node")
    ap.add_argument("--after", type=float, default=10.0, help="seconds after the flood before the last sample")
    ap.add_argument("--values", type=int, default=OVERSIZED_VALUES, help="float64 entries per message")
    ap.add_argument("--bound", type=float, default=BOUND_MIB, help="allowed RSS growth [MiB]")
    ap.add_argument("--json", type=Path, help="also write the measurements here")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_flood_") as tmp:
        for node in args.node or ["drive", "controller"]:
            rows.append(flood_node(node, args.duration, args.after, args.values, Path(tmp)))
    print(table(rows))
    print(json.dumps(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    ok = all(r["alive"] and r["exit_code"] == 0 and r["growth_peak_mib"] <= args.bound for r in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

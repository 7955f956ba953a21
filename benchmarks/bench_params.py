"""Live parameter sets on a running real-time loop: the reply time, and what they cost the drive.

    .venv/bin/python benchmarks/bench_params.py                      # 1 kHz, 10 sets per key
    .venv/bin/python benchmarks/bench_params.py --sets 4 --rt-priority 0 --json out/bench-params.json

The drive and the controller run in real time at ``--rate`` (drive and controller under SCHED_FIFO
``--rt-priority`` if permitted). A probe then alternates ``--sets`` quiet windows and ``--sets`` set
windows of ``--phase-s / --sets`` seconds each on the same pair (so the machine's noise hits both
alike); in each set window it calls ``set_parameters`` on ``/controller`` once per key, alternating
a value of each key that it has not set before, so that every set needs a new gain decision:

* ``control.Kp_xd`` (a new gain below the margin limit: one whole-loop check);
* ``control.T_F`` (the filter: a new loop, whose margins are searched again, and a whole-loop check
  and search).

The checks run off the loop (nodes.offloop) and each change applies a second later (core.switch).

Reported per key: the reply time seen by the caller (median and max, ms) and the drive's deadline misses
from the set to the end of its part of the window; per kind of window, summed, the misses (the
``deadline_misses`` counter of the drive's ``/diagnostics`` status, read at the first status after each
part of a window: a quiet window has as many parts as a set window, so both last as long). Every process
runs with ros_env(force_localhost=True) in a domain of its own.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dc_servo_friction.contract import DRIVE_STARTED
from dc_servo_friction.rosenv import private_domain_id, ros_env
from dc_servo_friction.system.plan import node_command, ros_args
from dc_servo_friction.system.probe import Probe

#: The keys set, each with its value in set window i (a new one every time: a new gain decision each).
KEYS: dict[str, Callable[[int], float]] = {
    "control.Kp_xd": lambda i: 0.05 + 0.002 * i,  # Kp = 5.0, 5.2, ... V/rad at x_d = 0.01 rad (limit 18.7)
    "control.T_F": lambda i: 1.0e-3 * (1.0 + 0.02 * (i + 1)),
}


def drive_counter(diagnostics: list[Any], name: str) -> int | None:
    """The newest value of counter ``name`` in the drive's diagnostics status (None if none yet)."""
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name.endswith("/drive"):
                values = {kv.key: kv.value for kv in status.values}
                return int(values.get(name, 0))
    return None


def run(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """Start the pair, run the two phases, stop it; return the measurements."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    domain = private_domain_id()
    env = ros_env(domain_id=domain, force_localhost=True)
    params = {
        "timing.mode": "realtime",
        "control.rate_hz": args.rate,
        "reference.duration": 600.0,
        "timing.rt_priority": args.rt_priority,
    }
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs = {n: tmp / f"{n}.log" for n in ("controller", "drive")}
    for n in ("controller", "drive"):
        extra = {"timing.drive_state_subscribers": 1} if n == "drive" else {}
        cmd = [*node_command(n), *ros_args({**params, **extra})]
        procs[n] = subprocess.Popen(cmd, env=env, stdout=logs[n].open("wb"), stderr=subprocess.STDOUT)
    probe = Probe(domain)
    try:
        diagnostics = probe.record("/diagnostics", DiagnosticArray, depth=10)
        client = AsyncParameterClient(probe.node, "controller")
        probe.wait_for(client.services_are_ready, 60.0, "the controller's parameter services")
        probe.wait_for(lambda: DRIVE_STARTED.encode() in logs["drive"].read_bytes(), 60.0, "the drive's loop")
        probe.spin_for(args.settle_s)

        def fresh_count() -> int:
            """The drive's deadline misses in the next diagnostics status."""
            n = len(diagnostics)
            probe.wait_for(lambda: len(diagnostics) > n, 5.0, "a diagnostics status")
            return drive_counter(diagnostics, "deadline_misses") or 0

        def set_once(key: str, value: float) -> None:
            sent = time.monotonic()
            future = client.set_parameters([Parameter(key, value=value)])  # type: ignore[no-untyped-call]
            probe.wait_for(future.done, 30.0, f"the reply to a set of {key}")
            replies[key].append((time.monotonic() - sent) * 1e3)
            result: Any = future.result()  # type: ignore[no-untyped-call]
            if not result.results[0].successful:
                msg = f"{key} refused: {result.results[0].reason}"
                raise RuntimeError(msg)

        replies: dict[str, list[float]] = {key: [] for key in KEYS}
        misses: dict[str, int] = dict.fromkeys(KEYS, 0)
        quiet = 0
        part = args.phase_s / args.sets / len(KEYS)
        for i in range(args.sets):  # quiet and set windows alternate: the machine's noise hits both alike
            # Each window in one part per key, each part ended by the next diagnostics status: a set window's
            # misses are counted per key, and a quiet window lasts as long.
            count = fresh_count()
            for _ in KEYS:
                probe.spin_for(part)
                now = fresh_count()
                quiet += now - count
                count = now
            for key, values in KEYS.items():
                end = time.monotonic() + part
                set_once(key, values(i))
                probe.spin_for(max(0.0, end - time.monotonic()))
                now = fresh_count()
                misses[key] += now - count
                count = now
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(2)
        for p in procs.values():
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        probe.close()
    return {
        "rate_hz": args.rate,
        "phase_s": args.phase_s,
        "sets_per_key": args.sets,
        "reply_ms": {k: {"median": statistics.median(v), "max": max(v)} for k, v in replies.items()},
        "deadline_misses_quiet": quiet,
        "deadline_misses_during_sets": sum(misses.values()),
        "deadline_misses_by_key": misses,
        "exit_codes": {n: p.returncode for n, p in procs.items()},
    }


def table(result: dict[str, Any], command: str) -> str:
    """The Markdown table of one run."""
    lines = [
        "| phase | key | sets | reply median / max [ms] | drive deadline misses |",
        "|---|---|---|---|---|",
        f"| quiet, {result['sets_per_key']} windows, {result['phase_s']:g} s | - | 0 | - | "
        f"{result['deadline_misses_quiet']} |",
    ]
    for key, r in result["reply_ms"].items():
        lines.append(
            f"| sets, {result['sets_per_key']} windows, {result['phase_s']:g} s | `{key}` | {result['sets_per_key']} | "
            f"{r['median']:.1f} / {r['max']:.1f} | {result['deadline_misses_by_key'][key]} |"
        )
    lines.append(
        f"| sets, {result['sets_per_key']} windows, {result['phase_s']:g} s | both | {2 * result['sets_per_key']} | | "
        f"{result['deadline_misses_during_sets']} |"
    )
    return f"`{command}` at {result['rate_hz']:g} Hz:\n\n" + "\n".join(lines) + "\n"


def main() -> int:
    """Run once; print the table (and JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate [Hz]")
    parser.add_argument("--sets", type=int, default=10, help="set windows (one set per key in each), as many quiet")
    parser.add_argument("--phase-s", type=float, default=20.0, help="total length of each kind of window [s]")
    parser.add_argument("--settle-s", type=float, default=2.0, help="running time before the phases [s]")
    parser.add_argument("--rt-priority", type=int, default=20, help="SCHED_FIFO priority (0: none)")
    parser.add_argument("--json", type=Path, help="write the measurements here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-params-") as tmp:
        result = run(args, Path(tmp))
    command = "benchmarks/bench_params.py " + " ".join(sys.argv[1:])
    print(table(result, command.strip()))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0 if all(code == 0 for code in result["exit_codes"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())

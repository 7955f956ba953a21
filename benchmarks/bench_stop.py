"""Shutdown under load: start the five nodes in real time, SIGINT them all at once, time every exit.

    .venv/bin/python benchmarks/bench_stop.py                              # 10 rounds, priority 20, a CPU hog
    .venv/bin/python benchmarks/bench_stop.py --rounds 5 --rt-priority 0 --hogs 0

Each round: recorder, model, controller, reference and drive in real time at 1 kHz (drive and
controller under SCHED_FIFO P, the recorder P - 1, as ``dc-servo run --rt-priority P``), ``--hogs``
busy loops beside them (default 1), RUN_S seconds of running, then SIGINT to all five at the same instant,
as a user's Ctrl-C in a terminal does. Reported per node: exit code and seconds from the SIGINT to the
exit. A node still alive after HANG_S is a hang: if gdb is installed its thread stacks are saved next
to the logs (``--keep DIR``), then it is killed by its PID. Exit status 0 if every node of every
round exited 0.

Every process runs with ros_env(force_localhost=True) in a domain of its own.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from dc_servo_friction.cli.common import add_set_option, set_overrides
from dc_servo_friction.cli.run import NODES, add_rt_priority, node_command, params_document
from dc_servo_friction.rosenv import pick_domain_id, ros_env

RUN_S = 6.0
HANG_S = 20.0
#: Log tails of the nodes that failed (exit != 0 or hung), by "round N node"; written to --json.
FAILED_LOGS: dict[str, list[str]] = {}
HOG = "import time\nend = time.monotonic() + 120\nwhile time.monotonic() < end:\n    pass"


def one_round(  # noqa: PLR0917 - the benchmark's few knobs
    i: int, tmp: Path, rt_priority: int, hogs: int, overrides: dict[str, Any], hang_s: float
) -> dict[str, tuple[int, float | None]]:
    """Run one round; return node -> (exit code, seconds from SIGINT to exit; None if it hung)."""
    values = {**overrides, "timing.mode": "realtime", "reference.duration": 60.0, "timing.wait_subscribers": 1}
    per_node = {
        "drive": {"timing.drive_state_subscribers": 4},
        "recorder": {"output": str(tmp / f"bag{i}"), "storage": "mcap"},
    }
    add_rt_priority(per_node, rt_priority)
    params = tmp / f"params{i}.yaml"
    params.write_text(yaml.safe_dump(params_document(values, per_node), sort_keys=False))
    env = ros_env(domain_id=pick_domain_id(salt=i), force_localhost=True)
    busy = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(hogs)]
    procs = {}
    for n in NODES:
        log = (tmp / f"{i}-{n}.log").open("wb")
        cmd = [*node_command(n), "--ros-args", "--params-file", str(params)]
        procs[n] = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    try:
        time.sleep(RUN_S)
        sent = time.monotonic()
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        took: dict[str, float] = {}
        while time.monotonic() - sent < hang_s and len(took) < len(procs):
            for n, p in procs.items():
                if n not in took and p.poll() is not None:
                    took[n] = time.monotonic() - sent
            time.sleep(0.01)
        for n, p in procs.items():
            if p.poll() is None and shutil.which("gdb"):
                gdb = ["gdb", "-p", str(p.pid), "-batch", "-ex", "thread apply all bt"]
                out = subprocess.run(gdb, capture_output=True, text=True, timeout=120, check=False).stdout
                (tmp / f"{i}-{n}.gdb.txt").write_text(out)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
            p.wait()
        for b in busy:
            b.kill()
            b.wait()
    result = {n: (int(p.returncode), round(took[n], 3) if n in took else None) for n, p in procs.items()}
    for n, (code, t) in result.items():
        if code != 0 or t is None:  # the logs may be temporary: keep the end (the watchdog's stacks) here
            tail = (tmp / f"{i}-{n}.log").read_text(errors="replace").splitlines()[-60:]
            (tmp / f"failed-{i}-{n}.txt").write_text("\n".join(tail) + "\n")
            FAILED_LOGS[f"round {i + 1} {n}"] = tail
    return result


def main() -> int:
    """Run the rounds; print one line per round and a summary (and JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--rt-priority", type=int, default=20, metavar="P", help="SCHED_FIFO priority (0: off)")
    parser.add_argument("--hogs", type=int, default=1, metavar="N", help="busy loops beside the nodes (default 1)")
    parser.add_argument("--keep", metavar="DIR", help="keep the logs (and gdb stacks of hangs) in DIR")
    parser.add_argument("--hang", type=float, default=HANG_S, metavar="S", help=f"hang after S s (default {HANG_S:g})")
    add_set_option(parser, "timing.stop_timeout=30 (every node; to catch a hang with gdb)")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args()
    overrides = set_overrides(parser, args)
    rounds = []
    with tempfile.TemporaryDirectory(prefix="bench_stop_") as tmpdir:
        tmp = Path(args.keep) if args.keep else Path(tmpdir)
        tmp.mkdir(parents=True, exist_ok=True)
        for i in range(args.rounds):
            r = one_round(i, tmp, args.rt_priority, args.hogs, overrides, args.hang)
            rounds.append(r)
            line = ", ".join(f"{n} {c} in {'HUNG' if t is None else f'{t:.2f} s'}" for n, (c, t) in r.items())
            print(f"round {i + 1}/{args.rounds}: {line}", flush=True)
    times = [t for r in rounds for _, t in r.values() if t is not None]
    bad = sum(1 for r in rounds for c, t in r.values() if c != 0 or t is None)
    summary = {
        "command": " ".join(sys.argv),
        "rounds": args.rounds,
        "rt_priority": args.rt_priority,
        "hogs": args.hogs,
        "overrides": overrides,
        "node_exits": len(times),
        "not_zero_or_hung": bad,
        "exit_s_median": round(statistics.median(times), 3) if times else None,
        "exit_s_max": round(max(times), 3) if times else None,
        "per_round": rounds,
        "failed_logs": FAILED_LOGS,
    }
    print(
        f"{len(times)} node exits after SIGINT: median {summary['exit_s_median']} s, max {summary['exit_s_max']} s; "
        f"{bad} not 0 or hung"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

"""Shutdown under load: start the five nodes in real time, SIGINT them, time every exit.

    .venv/bin/python benchmarks/bench_stop.py                        # 10 rounds, all at once, a CPU hog
    .venv/bin/python benchmarks/bench_stop.py --order sequential     # one at a time, as dc-servo run
    .venv/bin/python benchmarks/bench_stop.py --rounds 5 --rt-priority 0 --hogs 0

Each round: recorder, model, controller, reference and drive in real time at 1 kHz (drive and
controller under SCHED_FIFO P, the recorder P - 1, as ``dc-servo run --rt-priority P``), ``--hogs``
busy loops beside them (default 1). Once the drive reports that its loop runs ("peers up", at
most START_S after the spawn), ``--run-s`` seconds (default RUN_S) of running at 1 kHz, then
SIGINT: ``--order together`` to all five at the same instant, as a launch's Ctrl-C does;
``--order sequential`` one at a time in STOP_ORDER, as `dc-servo run` does
(:mod:`dc_servo_friction.system.stop` says why). A round whose drive never started is reported as
such and counts as a failure: it would test the shutdown of waiting nodes only. Reported per
node: exit code and seconds from its SIGINT to its exit; per round: the drive's samples. A node
still alive HANG_S after its SIGINT is a hang: if gdb is installed its thread stacks are saved
next to the logs (``--keep DIR``), then it is killed by its PID. Exit status 0 if every round
started and every node of every round exited 0.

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
from dc_servo_friction.contract import DRIVE_STARTED, timing_report_in
from dc_servo_friction.rosenv import pick_domain_id, ros_env
from dc_servo_friction.system.plan import NODES, STOP_ORDER, add_rt_priority, node_command, params_document
from dc_servo_friction.system.stop import SETTLE_S

RUN_S = 6.0
START_S = 60.0
HANG_S = 20.0
#: What the drive logs when its loop starts.
STARTED = DRIVE_STARTED.encode()
#: Log tails of the nodes that failed (exit != 0 or hung), by "round N node"; written to --json.
FAILED_LOGS: dict[str, list[str]] = {}
HOG = "import time\nend = time.monotonic() + 120\nwhile time.monotonic() < end:\n    pass"


def one_round(  # noqa: PLR0917 - the benchmark's few knobs
    i: int, tmp: Path, rt_priority: int, hogs: int, overrides: dict[str, Any], hang_s: float, run_s: float, order: str
) -> tuple[dict[str, tuple[int, float | None]], int | None]:
    """Run one round; return node -> (exit code, seconds from SIGINT to exit; None if it hung), drive samples.

    Drive samples: how many periods the drive ran before the SIGINT (0 if it never started).
    """
    values = {**overrides, "timing.mode": "realtime", "reference.duration": 60.0, "timing.wait_subscribers": 1}
    per_node: dict[str, dict[str, Any]] = {
        "drive": {"timing.drive_state_subscribers": 4},
        "recorder": {"recorder.output": str(tmp / f"bag{i}"), "recorder.storage": "mcap"},
    }
    add_rt_priority(per_node, rt_priority)
    params = tmp / f"params{i}.yaml"
    params.write_text(yaml.safe_dump(params_document(values, per_node), sort_keys=False))
    env = ros_env(domain_id=pick_domain_id(salt=i), force_localhost=True)
    busy = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(hogs)]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    for n in NODES:
        log = (tmp / f"{i}-{n}.log").open("wb")
        cmd = [*node_command(n), "--ros-args", "--params-file", str(params)]
        procs[n] = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    try:
        drive_log = tmp / f"{i}-drive.log"
        deadline = time.monotonic() + START_S
        while STARTED not in drive_log.read_bytes() and time.monotonic() < deadline:
            time.sleep(0.05)
        started = STARTED in drive_log.read_bytes()
        time.sleep(run_s if started else 0.0)
        took: dict[str, float] = {}
        if order == "together":
            took = _sigint_and_time(procs, hang_s)
        else:  # as `dc-servo run`: one at a time, each from its own SIGINT
            for n in STOP_ORDER:
                took.update(_sigint_and_time({n: procs[n]}, hang_s))
                time.sleep(SETTLE_S)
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
    return result, drive_samples(tmp / f"{i}-drive.log")


def _sigint_and_time(procs: dict[str, subprocess.Popen[bytes]], hang_s: float) -> dict[str, float]:
    """SIGINT every process of ``procs`` at once; return node -> seconds to its exit (absent if it hung)."""
    sent = time.monotonic()
    for p in procs.values():
        p.send_signal(signal.SIGINT)
    took: dict[str, float] = {}
    while time.monotonic() - sent < hang_s and len(took) < len(procs):
        for n, p in procs.items():
            if n not in took and p.poll() is not None:
                took[n] = time.monotonic() - sent
        time.sleep(0.01)
    return took


def drive_samples(log: Path) -> int | None:
    """Samples the drive ran before it stopped (its timing report), None if it printed none."""
    report = timing_report_in(log.read_text(errors="replace"))
    return None if report is None else int(report.get("samples", 0))


def main() -> int:
    """Run the rounds; print one line per round and a summary (and JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--rt-priority", type=int, default=20, metavar="P", help="SCHED_FIFO priority (0: off)")
    parser.add_argument("--hogs", type=int, default=1, metavar="N", help="busy loops beside the nodes (default 1)")
    parser.add_argument("--run-s", type=float, default=RUN_S, metavar="S", help=f"running time (default {RUN_S:g})")
    parser.add_argument(
        "--order",
        choices=("together", "sequential"),
        default="together",
        help="SIGINT all nodes at once (a launch's Ctrl-C; default) or one at a time (dc-servo run)",
    )
    parser.add_argument("--keep", metavar="DIR", help="keep the logs (and gdb stacks of hangs) in DIR")
    parser.add_argument("--hang", type=float, default=HANG_S, metavar="S", help=f"hang after S s (default {HANG_S:g})")
    add_set_option(parser, "timing.stop_timeout=30 (every node; to catch a hang with gdb)")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args()
    overrides = set_overrides(parser, args)
    rounds = []
    ran: list[int] = []
    with tempfile.TemporaryDirectory(prefix="bench_stop_") as tmpdir:
        tmp = Path(args.keep) if args.keep else Path(tmpdir)
        tmp.mkdir(parents=True, exist_ok=True)
        for i in range(args.rounds):
            r, samples = one_round(i, tmp, args.rt_priority, args.hogs, overrides, args.hang, args.run_s, args.order)
            rounds.append(r)
            ran.append(samples or 0)
            line = ", ".join(f"{n} {c} in {'HUNG' if t is None else f'{t:.2f} s'}" for n, (c, t) in r.items())
            print(f"round {i + 1}/{args.rounds}: drive ran {samples} samples; {line}", flush=True)
    times = [t for r in rounds for _, t in r.values() if t is not None]
    bad = sum(1 for r in rounds for c, t in r.values() if c != 0 or t is None)
    idle = sum(1 for n in ran if n == 0)
    summary = {
        "command": " ".join(sys.argv),
        "rounds": args.rounds,
        "rt_priority": args.rt_priority,
        "hogs": args.hogs,
        "run_s": args.run_s,
        "order": args.order,
        "overrides": overrides,
        "node_exits": len(times),
        "not_zero_or_hung": bad,
        "rounds_not_started": idle,
        "drive_samples_median": statistics.median(ran) if ran else None,
        "exit_s_median": round(statistics.median(times), 3) if times else None,
        "exit_s_max": round(max(times), 3) if times else None,
        "per_round": rounds,
        "failed_logs": FAILED_LOGS,
    }
    print(
        f"{len(times)} node exits after SIGINT: median {summary['exit_s_median']} s, max {summary['exit_s_max']} s; "
        f"{bad} not 0 or hung; the drive ran a median of {summary['drive_samples_median']} samples per round, "
        f"{idle} rounds never started"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    return 0 if bad == 0 and idle == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

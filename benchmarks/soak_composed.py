"""A long composed real-time run: flat memory of both processes and a complete bag.

    .venv/bin/python benchmarks/soak_composed.py                    # 10 minutes at 1 kHz, default scheduling
    .venv/bin/python benchmarks/soak_composed.py --duration 60 --json out/soak-composed.json

One ``dc-servo run --layout composed --timing realtime`` (no root, recorder on) in a domain of its own
with ros_env(force_localhost=True). Every 10 s the resident memory (VmRSS) of its two processes, the
container ``servo`` and the recorder, is read from /proc; the growth is from the first reading (10 s
after the loop started) to the last, limit 5 %. The bag's figures come from ``dc-servo analyze --json``:
the in-time fraction, the samples missing from the bag (the recorder's ``missing_samples``), the
periods at 0 V (DEGRADED). Prints a Markdown table and writes ``--json``.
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

RSS_GROWTH_LIMIT_PCT = 5.0
SAMPLE_S = 10.0


def _children(pid: int) -> dict[str, int]:
    """The processes whose parent is ``pid``, by the name of their executable (servo, recorder)."""
    out = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) != pid:
                continue
            argv = (stat.parent / "cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        words = [Path(a.decode(errors="replace")).name for a in argv if a]
        name = next((w for w in words if w in ("servo", "recorder")), None)
        if name is not None:
            out[name] = int(stat.parent.name)
    return out


def _rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def soak(duration: float, rate: float) -> dict[str, Any]:
    """The run and its figures."""
    with tempfile.TemporaryDirectory(prefix="soak-composed-") as name:
        out = Path(name) / "run"
        cli = [sys.executable, "-m", "dc_servo_friction.cli.main"]
        cmd = [*cli, "run", "--layout", "composed", "--timing", "realtime", "--duration", f"{duration:g}"]
        cmd += ["--set", f"control.rate_hz={rate:g}", "--out", str(out), "--quiet"]
        env = ros_env(domain_id=private_domain_id(), force_localhost=True)
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        rss: dict[str, list[float]] = {}
        log = out / "logs" / "servo.log"
        while proc.poll() is None and not (log.is_file() and "peers up: starting" in log.read_text(errors="replace")):
            time.sleep(0.2)
        next_at = time.monotonic() + SAMPLE_S
        while proc.poll() is None:
            time.sleep(max(0.0, next_at - time.monotonic()))
            next_at += SAMPLE_S
            for who, pid in _children(proc.pid).items():
                value = _rss_mib(pid)
                if value is not None:
                    rss.setdefault(who, []).append(value)
        err = proc.stderr.read() if proc.stderr else ""
        if proc.returncode != 0:
            print(err[-3000:], file=sys.stderr)
            return {"error": f"dc-servo run exited {proc.returncode}"}
        report = out / "analysis.json"
        analyze = [*cli, "analyze", str(out / "bag"), "--json", str(report), "--quiet"]
        subprocess.run(analyze, check=True, env=env, stdout=subprocess.DEVNULL)
        bag = json.loads(report.read_text())["bags"][0]
    loop = bag["loop"]
    recorder: dict[str, Any] = next((v for k, v in loop["diagnostics"].items() if k.endswith("recorder")), {})
    growth = {
        who: round(100.0 * (v[-2] - v[0]) / v[0], 2) for who, v in rss.items() if len(v) >= 3 and v[0] > 0
    }  # the last reading may fall into the shutdown
    return {
        "duration_s": duration,
        "rate_hz": rate,
        "in_time_fraction": loop["in_time_fraction"],
        "latency_p99_ms": loop["latency_p99_ms"],
        "missing_samples": int(recorder["missing_samples"]["last"]) if "missing_samples" in recorder else None,
        "skipped_periods": loop["skipped_periods"],
        "degraded_periods": loop.get("degraded_periods", -1),
        "samples": bag["samples"],
        "rss_mib": {who: [round(x, 1) for x in v] for who, v in rss.items()},
        "rss_growth_pct": growth,
    }


def table(r: dict[str, Any]) -> str:
    """The Markdown table of one soak."""
    if "error" in r:
        return f"| soak | failed: {r['error']} |\n"
    growth = ", ".join(f"{who} {g:+.2f} %" for who, g in r["rss_growth_pct"].items())
    flat = all(abs(g) <= RSS_GROWTH_LIMIT_PCT for g in r["rss_growth_pct"].values())
    lines = [
        "| what | measured | limit | |",
        "|---|---|---|---|",
        f"| RSS growth, 10 s after the start to the end | {growth} | ≤ {RSS_GROWTH_LIMIT_PCT:g} % | "
        f"{'met' if flat else '**missed**'} |",
        f"| samples missing from the bag | {r['missing_samples']} of {r['samples']} | 0 | "
        f"{'met' if r['missing_samples'] == 0 else '**missed**'} |",
        f"| in time / latency p99 | {100 * r['in_time_fraction']:.2f} % / {r['latency_p99_ms']:.2f} ms | | |",
        f"| skipped periods / at 0 V (DEGRADED) | {r['skipped_periods']} / {max(r['degraded_periods'], 0)} | | |",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    """Run, print the table, write --json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="run [s] (default 600)")
    parser.add_argument("--rate", type=float, default=1000.0, help="control.rate_hz (default 1000)")
    parser.add_argument("--json", type=Path, help="write the result here")
    args = parser.parse_args()
    result = soak(args.duration, args.rate)
    command = shlex.join(["benchmarks/soak_composed.py", *sys.argv[1:]])
    print(f"`{command}`:\n")
    print(table(result))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"command": command, **result}, indent=2) + "\n")
    return 0 if "error" not in result else 1


if __name__ == "__main__":
    sys.exit(main())

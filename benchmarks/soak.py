"""`make soak`: a long real-time run of all five nodes; writes SOAK.md.

Checks what a long run must keep flat: each node's resident memory (growth <= 5 % from 10 s after
start to the end), the recorder's queue, and that the recorder keeps up: every drive/state sample
is either recorded or counted as lost in transport. Usage:
``python benchmarks/soak.py [--duration 600] [--rt-priority 20]``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_ros import table  # noqa: E402
from run_all import machine  # noqa: E402

RSS_GROWTH_LIMIT_PCT = 5.0


def section(doc: dict[str, Any], label: str) -> tuple[list[str], bool]:
    """Markdown of one soak run and whether it met every limit."""
    rt = next(r for r in doc["results"] if r["mode"] == "realtime")
    checks = []
    for name, s in rt["nodes"].items():
        g = s["rss_growth_pct"]
        if g is not None:
            checks.append((f"{name}: RSS growth {g} % (limit {RSS_GROWTH_LIMIT_PCT:g} %)", g <= RSS_GROWTH_LIMIT_PCT))
        if s["exit_code"] != 0:
            checks.append((f"{name}: exit code {s['exit_code']}", False))
    rec = rt.get("recorder")
    if rec:
        # The drive publishes every period it does not skip; the recorder must have every one of them.
        published = rt["drive_samples"] - (rt.get("skipped_periods") or 0)
        short = published - rec["drive_state_received"]
        checks.append(
            (
                f"recorder: {rec['drive_state_received']} of the {published} drive/state samples published received "
                f"({max(0, short)} lost in transport); {rec['missing_samples']} samples missing on all topics "
                f"(skipped periods included, all counted in the bag); {rec['dropped']} dropped from its queue; "
                f"max queue {rec['max_queue']}",
                rec["dropped"] == 0 and short <= 0.001 * published,
            )
        )
    lines = [
        f"## {label}",
        "",
        f"The run: `python {doc.get('command')}`; load before: {doc.get('load_average_before')}.",
        "",
        "| check | result |",
        "|---|---|",
        *[f"| {text} | {'ok' if ok else '**exceeded**'} |" for text, ok in checks],
        "",
        table(doc["results"]),
        "",
    ]
    return lines, all(ok for _, ok in checks)


def main(argv: list[str] | None = None) -> int:
    """Run the soaks and write the report; exit 1 if a limit is exceeded."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=600.0, help="real-time run length [s] (default 600)")
    parser.add_argument("--rt-priority", type=int, default=20, help="SCHED_FIFO priority of the critical nodes")
    parser.add_argument(
        "--rate-hz", type=float, nargs="+", default=[1000.0, 500.0], help="control rates, one soak each"
    )
    parser.add_argument("--output", default="SOAK.md", help="report file (default SOAK.md)")
    parser.add_argument(
        "--from-json", metavar="FILE", nargs="+", help="one finished run's JSON per rate, instead of running"
    )
    args = parser.parse_args(argv)
    lines = [
        "# Soak",
        "",
        f"Written by `python benchmarks/soak.py --duration {args.duration:g} --rt-priority {args.rt_priority} "
        f"--rate-hz {' '.join(f'{r:g}' for r in args.rate_hz)}` (`make soak`) on {dt.date.today().isoformat()}; "
        f"machine: {machine()}. Each run: all five nodes in real time; drive, controller (priority P) and "
        "recorder (P - 1) under SCHED_FIFO. Memory growth is measured from 10 s after start to the end.",
        "",
    ]
    ok_all = True
    for i, rate in enumerate(args.rate_hz):
        if args.from_json:
            out = Path(args.from_json[i])
        else:
            out = ROOT / "out" / f"soak-{rate:g}hz.json"
            out.parent.mkdir(parents=True, exist_ok=True)
            cmd = [
                sys.executable, "benchmarks/bench_ros.py", "--duration", f"{args.duration:g}", "--skip-lockstep",
                "--rt-priority", str(args.rt_priority), "--rate-hz", f"{rate:g}", "--json", str(out.relative_to(ROOT)),
            ]  # fmt: skip
            print("[soak] $", " ".join(cmd[1:]), file=sys.stderr, flush=True)
            subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True)
        section_lines, ok = section(json.loads(out.read_text(encoding="utf-8")), f"{rate:g} Hz")
        lines += section_lines
        ok_all = ok_all and ok
    (ROOT / args.output).write_text("\n".join(lines), encoding="utf-8")
    print(f"[soak] wrote {ROOT / args.output}", file=sys.stderr)
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())

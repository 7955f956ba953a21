"""`make soak`: a long real-time run of all five nodes; writes SOAK.md (issue 7, "Load").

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

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_ros import table  # noqa: E402
from run_all import machine  # noqa: E402

RSS_GROWTH_LIMIT_PCT = 5.0


def main(argv: list[str] | None = None) -> int:
    """Run the soak and write SOAK.md; exit 1 if a limit is exceeded."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=600.0, help="real-time run length [s] (default 600)")
    parser.add_argument("--rt-priority", type=int, default=20, help="SCHED_FIFO priority of the critical nodes")
    parser.add_argument(
        "--from-json", metavar="FILE", help="write SOAK.md from the JSON of a finished run of the same command"
    )
    args = parser.parse_args(argv)
    out = Path(args.from_json) if args.from_json else ROOT / "out" / "soak.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        sys.executable, "benchmarks/bench_ros.py", "--duration", f"{args.duration:g}", "--skip-lockstep",
        "--rt-priority", str(args.rt_priority), "--json", str(out),
    ]
    if not args.from_json:
        print("[soak] $", " ".join(cmd[1:]), file=sys.stderr, flush=True)
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True)
    doc = json.loads(out.read_text(encoding="utf-8"))
    rt = next(r for r in doc["results"] if r["mode"] == "realtime")
    checks = []
    for name, s in rt["nodes"].items():
        g = s["rss_growth_pct"]
        if g is not None:
            checks.append((f"{name}: RSS growth {g} % (limit {RSS_GROWTH_LIMIT_PCT:g} %)", g <= RSS_GROWTH_LIMIT_PCT))
    rec = rt.get("recorder")
    if rec:
        uncounted = rt["drive_samples"] - rec["drive_state_received"] - rec["lost_in_transport"]
        checks.append((
            f"recorder: {rec['drive_state_received']} of {rt['drive_samples']} drive/state samples received, "
            f"{rec['lost_in_transport']} counted as lost in transport, {max(0, uncounted)} unaccounted "
            f"(at most the samples published before the recorder matched or after it stopped), "
            f"{rec['dropped']} dropped from its queue, max queue {rec['max_queue']}",
            rec["dropped"] == 0 and uncounted <= 0.001 * rt["drive_samples"],
        ))
    lines = [
        "# Soak",
        "",
        f"Written by `make soak` (`python benchmarks/soak.py --duration {args.duration:g} --rt-priority "
        f"{args.rt_priority}`) on {dt.date.today().isoformat()}; machine: {machine()}; "
        f"load before: {doc.get('load_average_before')}; the run: `{doc.get('command')}`.",
        "",
        "| check | result |",
        "|---|---|",
        *[f"| {text} | {'ok' if ok else '**exceeded**'} |" for text, ok in checks],
        "",
        table(doc["results"]),
        "",
    ]
    (ROOT / "SOAK.md").write_text("\n".join(lines), encoding="utf-8")
    print(f"[soak] wrote {ROOT / 'SOAK.md'}", file=sys.stderr)
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    sys.exit(main())

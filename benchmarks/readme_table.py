"""The README's result tables, made from the JSON files that `make bench` and `make soak` leave in out/.

    .venv/bin/python benchmarks/readme_table.py results        # print one table (results or performance)
    .venv/bin/python benchmarks/readme_table.py --update       # rewrite both tables in README.md
    .venv/bin/python benchmarks/readme_table.py --update results   # only this one

``--update`` replaces what stands between ``<!-- readme_table.py NAME -->`` and ``<!-- /readme_table.py -->``
in README.md; a table whose JSON files are missing is left as it was. Rewrite the performance table only
after a whole `make bench` and `make soak`: it has one row per JSON file found. Every figure comes from those files
(medians where a setting ran more than once); nothing is typed in.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "out"
README = ROOT / "README.md"
#: The title bench_offline.py gives each of its JSON sections.
COMPENSATION = "1. Compensation per mode and scale (offline engine)"
ROBUSTNESS = "2. Robustness: wrong controller model, different plant friction (paper reference)"
RATES = "8. The default at every rate (paper reference)"
MARGINS = "9. Whole-loop margins of the default per rate (nominal, presliding, +-20 % family)"
MAP = "10. Operating map: rate x lead x tau_q x amplitude (inverse_model, guarded)"
SUBSTEPS = "11. Plant sub-steps: convergence of the paper result"
#: A result whose RMS voltage step exceeds this is chattering [V] (analysis.metrics.CHATTER_LIMIT_V).
CHATTER_V = 0.1
DESIGN = ROOT / "docs" / "design.md"
#: Words for the modes in the results table.
MODE_LABELS = {
    "none": '`none` (the paper\'s "without compensation")',
    "inverse_model": "`inverse_model`, û_A from the command (**default**)",
    "model_following": "`model_following`",
    "integral": "`integral` (PI baseline)",
    "lugre_feedforward": "`lugre_feedforward` (model-based, exact friction parameters)",
}


def _load(name: str) -> dict[str, Any] | None:
    p = OUT / name
    return dict(json.loads(p.read_text())) if p.exists() else None


def _runs(prefix: str, mode: str) -> list[dict[str, Any]]:
    runs = []
    for p in sorted(OUT.glob(f"{prefix}*.json")):
        runs += [r for r in json.loads(p.read_text())["results"] if r["mode"] == mode]
    return runs


def _med(values: list[Any]) -> float:
    return float(statistics.median([float(v) for v in values if v is not None]))


def _verdict(ok: bool) -> str:
    return "met" if ok else "**missed**"


def _realtime_row(label: str, runs: list[dict[str, Any]]) -> str:
    frac = _med([r["in_time_fraction"] for r in runs])
    p99 = _med([r["command_latency_ms"]["p99"] for r in runs])
    rate = _med([r["achieved_rate_hz"] for r in runs])
    return (
        f"| {label} (x{len(runs)}) | {100 * frac:.1f} % in time, latency p99 {p99:.2f} ms, {rate:.0f} Hz achieved "
        f"| ≥ 99 % in time | {_verdict(frac >= 0.99)} |"
    )


def results_table() -> str | None:
    """The offline result per mode on the paper reference (out/bench-offline.json), or None without it."""
    off = _load("bench-offline.json")
    if not off:
        return None
    paper = [r for r in off[COMPENSATION] if r["reference"] == "paper"]
    literal = next(r for r in off[ROBUSTNESS] if r["case"] == "nominal" and r.get("u_hat_source") == "measured")
    lines = [
        f"| paper reference (A = {paper[0]['amplitude_rad']:g} rad) | Kp [V/rad] | RMS error [rad] | vs none "
        "| voltage chatter du [V] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in paper:
        lines.append(
            f"| {MODE_LABELS[r['mode']]} | {r['kp']:.3g} | {r['rms_error_rad']:.2e} | {_gain(r['ratio_vs_none'], r)} "
            f"| {r['voltage_chatter_v']:.3f} |"
        )
        if r["mode"] == "inverse_model":
            lines.append(
                f"| `inverse_model`, û_A from the measured current (the paper's literal eq. 9) | | "
                f"{literal['rms_error_rad']:.2e} | {_gain(literal['ratio'], literal)} | "
                f"{literal['voltage_chatter_v']:.3f} |"
            )
    return "\n".join(lines)


def _gain(ratio: float, row: dict[str, Any]) -> str:
    """A gain vs none, marked **chattering** when the run's RMS voltage step exceeds CHATTER_V."""
    return f"{ratio:.1f}×" + (" (**chattering**)" if row["voltage_chatter_v"] > CHATTER_V else "")


def targets_table() -> str | None:
    """The default against its targets: every scale at 1 kHz, the paper reference at every rate."""
    off = _load("bench-offline.json")
    if not off or RATES not in off:
        return None
    lines = ["| case | default: vs none, du [V] | target | |", "| --- | --- | --- | --- |"]
    floors = {1.0e-4: 1.0, 1.0e-3: 5.0, 1.0e-2: 20.0}
    for r in off[COMPENSATION]:
        if r["reference"] != "scales" or r["mode"] != "inverse_model":
            continue
        floor = floors.get(r["amplitude_rad"])
        clean = r["voltage_chatter_v"] <= CHATTER_V
        target = f"≥ {floor:g}×, du ≤ {CHATTER_V:g} V" if floor else f"du ≤ {CHATTER_V:g} V"
        ok = clean and (floor is None or r["ratio_vs_none"] >= floor)
        lines.append(
            f"| 1 kHz, A = {r['amplitude_rad']:g} rad | {r['ratio_vs_none']:.2f}×, {r['voltage_chatter_v']:.3f} "
            f"| {target} | {_verdict(ok)} |"
        )
    for r in off[RATES]:
        clean = r["voltage_chatter_v"] <= CHATTER_V
        if not r["friction"]:
            ok = r["rms_error_rad"] <= 2.0 * r["none_rms_rad"] and clean
            target = "stable: RMS ≤ 2× none's"
        elif r["rate_hz"] == 2000.0:
            ok, target = clean and r["ratio_vs_none"] >= 30.0, f"≥ 30×, du ≤ {CHATTER_V:g} V"
        else:
            ok, target = clean, f"du ≤ {CHATTER_V:g} V"
        label = f"{r['rate_hz']:g} Hz, paper reference, friction {'on' if r['friction'] else 'off'}"
        lines.append(
            f"| {label} | {r['ratio_vs_none']:.2f}×, {r['voltage_chatter_v']:.3f} | {target} | {_verdict(ok)} |"
        )
    return "\n".join(lines)


def _span(values: list[float]) -> str:
    return f"{min(values):.1f}–{max(values):.1f}×"


def claims_table() -> str | None:
    """The figures docs/design.md argues with, from out/bench-offline.json."""
    off = _load("bench-offline.json")
    if not off:
        return None
    rob = off[ROBUSTNESS]

    def cases(mode: str, prefix: str, src: str | None = "command") -> list[float]:
        return [
            r["ratio"]
            for r in rob
            if r["mode"] == mode and r["case"].startswith(prefix) and (src is None or r.get("u_hat_source") == src)
        ]

    literal = {r["case"]: r["ratio"] for r in rob if r["mode"] == "inverse_model" and r["u_hat_source"] == "measured"}
    lines = ["| claim | measured |", "| --- | --- |"]
    spans = (
        ("default over every ±20 % error of R_A, L_A, Kφ, J (controller model)", cases("inverse_model", "controller")),
        ("default when the plant's friction changes (Fc, Fs ×2; σ0 ×10; vs ÷2)", cases("inverse_model", "plant")),
        ("`lugre_feedforward` when the plant's friction changes", cases("lugre_feedforward", "plant", None)),
    )
    lines += [f"| {label} | {_span(values)} |" for label, values in spans]
    lines.append(
        f"| literal eq. 9 (û_A measured): nominal, R_A ×0.8, R_A ×1.2 | {literal['nominal']:.1f}×, "
        f"{literal['controller R_A x0.8']:.1f}×, {literal['controller R_A x1.2']:.1f}× |"
    )
    for r in off[COMPENSATION]:
        if r["reference"] == "scales" and r["mode"] == "inverse_model":
            a = r["amplitude_rad"]
            lines.append(
                f"| default at A = {a:g} rad: vs none; deviation θ − θ0 from the no-load model, RMS / A and max / A | "
                f"{r['ratio_vs_none']:.2f}×; {r['model_deviation_rms_rad'] / a:.1%}, "
                f"{r['model_deviation_max_rad'] / a:.1%} |"
            )
    sub = off.get(SUBSTEPS)
    if sub:
        default = next(r for r in sub if r["substeps"] == 10)
        lines.append(
            f"| default's 10 plant sub-steps against {sub[-1]['substeps']}: RMS error, gain vs none | "
            f"{default['relative_error']:+.2%}, {default['ratio_error']:+.2%} |"
        )
    return "\n".join(lines)


#: bench_layout.py's rows with a target: (label start, target text, test of the row and the baselines).
LAYOUT_TARGETS: tuple[tuple[str, str, Callable[[dict[str, Any], dict[str, Any]], bool]], ...] = (
    (
        "composed, default scheduling, 1 kHz, a CPU hog",
        "≥ 97 % in time",
        lambda r, _b: r["in_time_fraction"] >= 0.97,
    ),
    (
        "composed, default scheduling, 1 kHz",
        "≥ 99 % in time, 0 missing, p99 ≤ 0.7 ms",
        lambda r, _b: r["in_time_fraction"] >= 0.99 and r["missing_samples"] == 0 and r["latency_p99_ms"] <= 0.7,
    ),
    (
        "processes, SCHED_FIFO",
        "≥ the two-process ping-pong under SCHED_FIFO",
        lambda r, b: r["in_time_fraction"] >= b.get("fifo", 1.0),
    ),
    (
        "composed, lock-step",
        "≥ 2000 / s, 0 missing",
        lambda r, _b: r["periods_per_s"] >= 2000 and not r["missing_samples"],
    ),
    (
        "processes, lock-step",
        "≥ 1200 / s, 0 missing",
        lambda r, _b: r["periods_per_s"] >= 1200 and not r["missing_samples"],
    ),
)


def _layout_rows() -> list[str]:
    """The rows of bench_layout.py (one run, the baselines beside them), or none without its JSON."""
    data = _load("bench-layout.json")
    if not data:
        return []
    results = data["results"]
    fifo: dict[str, Any] = next(
        (r for r in results if r["label"].startswith("ping-pong, two processes, SCHED_FIFO")), {}
    )
    base = {"fifo": fifo["in_time_fraction"]} if "in_time_fraction" in fifo else {}
    lines = []
    for r in results:
        if "error" in r:
            lines.append(f"| {r['label']} (bench_layout.py, one run) | failed | | |")
            continue
        target = next(((t, ok) for start, t, ok in LAYOUT_TARGETS if r["label"].startswith(start)), None)
        if "lock-step" in r["label"]:
            got = f"{r['periods_per_s']:.0f} periods / s, {r['missing_samples']} samples missing"
        elif "missed" in r:
            got = f"{100 * r['in_time_fraction']:.1f} % in time, round trip p99 {r['rtt_p99_ms']:.2f} ms"
        else:
            got = (
                f"{100 * r['in_time_fraction']:.1f} % in time, latency p99 {r['latency_p99_ms']:.2f} ms, "
                f"{r['missing_samples']} samples missing"
            )
        goal, verdict = ("", "") if target is None else (target[0], _verdict(target[1](r, base)))
        lines.append(f"| {r['label']} (bench_layout.py, one run) | {got} | {goal} | {verdict} |")
    return lines


def performance_table() -> str | None:
    """The timing figures of the ROS system and the offline engine, or None without any JSON file."""
    lines = ["| what | measured (median) | target | |", "|---|---|---|---|"]
    off = _load("bench-offline.json")
    if off:
        s = off["speed"]
        ok = min(s["rtf_none"], s["rtf_inverse_model"]) >= 1000.0
        lines.append(
            f"| offline engine, `paper`, real-time factor (none / default compensation) | "
            f"{s['rtf_none']:.0f}× / {s['rtf_inverse_model']:.0f}× | ≥ 1000× | {_verdict(ok)} |"
        )
        lines.append(f"| one drive period (10 LuGre sub-steps) | {s['drive_period_us']:.1f} µs | | |")
    lines += _layout_rows()
    ls = _runs("bench-ros-SCHED_FI-", "lockstep")
    if ls and not _load("bench-layout.json"):
        rate = _med([r["lockstep_periods_per_wall_s"] for r in ls])
        got = _med([r["recorder"]["drive_state_received_pct"] for r in ls if r.get("recorder")])
        lines.append(
            f"| lock-step, five processes, ordinary scheduling (x{len(ls)}) | {rate:.0f} periods / s, recorder got "
            f"{got:.1f} % of the samples | ≥ 1000 / s | {_verdict(rate >= 1000)} |"
        )
    fifo = _runs("bench-ros-SCHED_FI-", "realtime") if not _load("bench-layout.json") else []
    prio = _load("bench-ros-SCHED_FI-0.json")
    prio_s = f"{prio['rt_priority']}, recorder {prio['rt_priority'] - 1}" if prio else "P, recorder P - 1"
    if fifo:
        lines.append(_realtime_row(f"real time 1 kHz, drive + controller SCHED_FIFO {prio_s}", fifo))
    default = _runs("bench-ros-default_-", "realtime")
    if default and not _load("bench-layout.json"):
        lines.append(_realtime_row("real time 1 kHz, default scheduling", default))
    hog = _runs("bench-ros-hog", "realtime")
    if hog and not _load("bench-layout.json"):
        lines.append(_realtime_row("real time 1 kHz, SCHED_FIFO, plus a CPU hog", hog))
    for order, label in (
        ("sequential", "shutdown: SIGINT one at a time, as `dc-servo run`"),
        ("together", "shutdown: SIGINT to all five at once, as a launch's Ctrl-C"),
    ):
        stop = _load(f"bench-stop-{order}.json")
        if stop:
            bad = stop["not_zero_or_hung"] + stop["rounds_not_started"]
            lines.append(
                f"| {label}, SCHED_FIFO + CPU hog ({stop['rounds']} rounds) | "
                f"{stop['node_exits']} exits, median {stop['exit_s_median']} s, max {stop['exit_s_max']} s; "
                f"{stop['not_zero_or_hung']} not 0 or hung | every node exits 0 | {_verdict(bad == 0)} |"
            )
    composed = _load("soak-composed.json")
    if composed and "error" not in composed:
        growth = composed["rss_growth_pct"]
        worst = max(growth, key=lambda n: abs(growth[n]))
        ok = all(abs(g) <= 5.0 for g in growth.values()) and composed["missing_samples"] == 0
        lines.append(
            f"| 10-minute soak, composed, {composed['rate_hz']:g} Hz, default scheduling (soak_composed.py) | "
            f"{100 * composed['in_time_fraction']:.1f} % in time; largest RSS growth {worst} {growth[worst]} %; "
            f"{composed['missing_samples']} samples missing | RSS growth ≤ 5 %, 0 missing | {_verdict(ok)} |"
        )
    for hz in (1000, 500):
        soak = _load(f"soak-{hz}hz.json")
        if not soak:
            continue
        r = next(r for r in soak["results"] if r["mode"] == "realtime")
        growth = {n: s["rss_growth_pct"] for n, s in r["nodes"].items() if s["rss_growth_pct"] is not None}
        worst = max(growth, key=lambda n: growth[n])
        ok = growth[worst] <= 5.0 and all(s["exit_code"] == 0 for s in r["nodes"].values())
        rec = r["recorder"]
        missing = 100.0 * rec["missing_samples"] / (rec["written"] + rec["missing_samples"])
        lines.append(
            f"| 10-minute soak at {hz} Hz ([SOAK.md](SOAK.md)) | {100 * r['in_time_fraction']:.1f} % in time; largest "
            f"RSS growth {worst} {growth[worst]} %; {missing:.1f} % of the samples missing, all counted | "
            f"RSS growth ≤ 5 % | {_verdict(ok)} |"
        )
    return "\n".join(lines) if len(lines) > 2 else None


TABLES: dict[str, Callable[[], str | None]] = {
    "results": results_table,
    "targets": targets_table,
    "performance": performance_table,
    "claims": claims_table,
}
#: The file each table stands in (README.md unless listed).
FILES: dict[str, Path] = {"claims": DESIGN, "targets": DESIGN}


def _row_key(row: str) -> str:
    """What a table row measures: its first cell up to a parenthesis (``(x3)``, rounds) or a comma."""
    return re.split(r"[(,]", row.strip("| ").split("|")[0])[0].strip()


def _merged(old: str, new: str) -> str:
    """``new``'s rows, then the rows of ``old`` that ``new`` does not measure (their JSON is absent this time).

    ``make bench`` writes every JSON file; a partial run (one benchmark) refreshes its own rows only.
    """
    head, rows = new.split("\n")[:2], new.split("\n")[2:]
    measured = {_row_key(r) for r in rows}
    kept = [r for r in old.split("\n")[2:] if r.startswith("|") and _row_key(r) not in measured]
    return "\n".join([*head, *rows, *kept])


def update(readme: Path, names: list[str]) -> list[str]:
    """Rewrite the marked tables ``names`` from the JSON files that exist; return the names rewritten.

    Each table stands in ``readme`` or in its file of :data:`FILES`. A row whose JSON file is absent
    keeps its figures from the last run that had it.
    """
    done = []
    for name in names:
        path = FILES.get(name, readme)
        text = path.read_text(encoding="utf-8")
        table = TABLES[name]()
        pattern = re.compile(rf"(<!-- readme_table.py {name} -->\n)(.*?)(\n<!-- /readme_table.py -->)", re.S)
        found = pattern.search(text)
        if table is None or found is None:
            continue
        text = text[: found.end(1)] + _merged(found.group(2), table) + text[found.start(3) :]
        path.write_text(text, encoding="utf-8")
        done.append(name)
    return done


def main(argv: list[str] | None = None) -> int:
    """Print one table, or rewrite README.md's tables with ``--update``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("table", nargs="?", choices=sorted(TABLES), help="the table to print (or to update)")
    parser.add_argument("--update", action="store_true", help="rewrite the marked table(s) in README.md")
    args = parser.parse_args(argv)
    if args.update:
        done = update(README, [args.table] if args.table else list(TABLES))
        print(f"readme_table: rewrote {', '.join(done) or 'nothing (no JSON in out/)'}", file=sys.stderr)
        return 0
    table = TABLES[args.table or "performance"]()
    if table is None:
        print(f"readme_table: no JSON in {OUT.relative_to(ROOT)}/ for the {args.table} table", file=sys.stderr)
        return 1
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

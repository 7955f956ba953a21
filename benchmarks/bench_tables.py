"""BENCHMARKS.md sections 2 and 3 from `dc-servo sweep` tables: robustness, and error vs Kp x_d.

Usage: ``python benchmarks/bench_tables.py [--json FILE] [--markdown FILE]``

Each table is made from the CSV tables of the `dc-servo sweep` commands printed above it (run from
the checkout, as a user would type them); this script only reads those tables (pandas) and lays
them out. bench_offline.py puts both sections into its report.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dc_servo_friction.analysis.metrics import CHATTER_LIMIT_V, is_chattering
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schedule import max_gain
from dc_servo_friction.sweep.plant import PLANT_FRICTION
from dc_servo_friction.sweep.summary import METRIC, with_ratio_vs_none
from dc_servo_friction.sweep.table import read

if TYPE_CHECKING:
    import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
OUT = Path("out") / "bench-tables"

#: Columns of the robustness table after ``none``: (mode, u_hat_source of its runs).
ROBUST_COLUMNS: tuple[tuple[str, str], ...] = (
    ("inverse_model", "measured"),
    ("inverse_model", "command"),
    ("lugre_feedforward", "command"),
    ("model_following", "command"),
)
#: The default's column: its chatter and its margins against the true plant get their own columns.
DEFAULT_COLUMN = ("inverse_model", "command")
#: Marks a chattering cell (RMS voltage step above the chatter limit).
CHATTER_MARK = "!"
#: Worker processes of the sweeps (0: the sweep's default, every core).
WORKERS = 0
#: The controller parameters whose nominal value is off by a factor, and the factors.
NOMINAL_KEYS: tuple[str, ...] = ("R_A", "L_A", "K_phi", "J")
NOMINAL_FACTORS: tuple[float, ...] = (0.8, 1.2)
#: The Kp x_d grid of the gain table [V].
KP_XD: tuple[float, ...] = (0.03, 0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 1.0, 1.2, 1.5)


def fmt_ratio(x: float) -> str:
    """Ratio with one decimal, or 'diverged'."""
    return f"{x:.1f}x" if math.isfinite(x) else "diverged"


def sweep(name: str, options: Sequence[str]) -> tuple[str, pd.DataFrame]:
    """Run ``dc-servo sweep OPTIONS --out out/bench-tables/NAME.csv`` from the checkout (afresh).

    Returns:
        (the command as typed, the sweep's table).
    """
    out = OUT / f"{name}.csv"
    for old in (ROOT / out, ROOT / out.with_suffix(".summary.json")):
        old.unlink(missing_ok=True)
    args = ["sweep", *options, *(["--workers", str(WORKERS)] if WORKERS else []), "--out", str(out)]
    command = "dc-servo " + shlex.join(args)
    print(f"[bench_tables] $ {command}", file=sys.stderr, flush=True)
    proc = subprocess.run(
        [sys.executable, "-m", "dc_servo_friction.cli.main", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    # Exit 1: a run diverged (a result the table shows), not a failed sweep.
    if proc.returncode not in (0, 1):
        raise subprocess.CalledProcessError(proc.returncode, command, proc.stdout, proc.stderr)
    return command, read(ROOT / out)


def _values(key: str, values: Sequence[float]) -> str:
    return f"{key}={','.join(repr(v) for v in values)}"


def _ratios(frame: pd.DataFrame) -> dict[tuple[int, str, str], float]:
    """ratio_vs_none by (point, mode, u_hat_source); a diverged run has none."""
    r = with_ratio_vs_none(frame)
    pairs = zip(r["point"], r["mode"], r["compensation.u_hat_source"], r["ratio_vs_none"], strict=True)
    return {(int(p), str(m), str(u)): float(x) for p, m, u, x in pairs}


def _robust_row(label: str, frame: pd.DataFrame, where: dict[str, float]) -> tuple[str, list[dict[str, object]]]:
    """The table row of the runs of ``frame`` at the swept values ``where`` (both u_hat_source points)."""
    ratios = _ratios(frame)
    case = frame[(frame[list(where)] == list(where.values())).all(axis=1)] if where else frame
    source = case["compensation.u_hat_source"]
    none = float(case[(case["mode"] == "none") & (source == "command")][METRIC].iloc[0])
    cells, rows = [label, f"{none:.2e}"], []
    default = None
    for mode, src in ROBUST_COLUMNS:
        run = case[(case["mode"] == mode) & (source == src)].iloc[0]
        ratio = ratios.get((int(run["point"]), mode, src), math.nan)
        chatter = float(run["voltage_chatter_v"])
        cells.append(fmt_ratio(ratio) + (CHATTER_MARK if is_chattering(chatter) else ""))
        extra = {"u_hat_source": src} if mode == "inverse_model" else {}
        rows.append(
            {
                "case": label,
                "mode": mode,
                **extra,
                "rms_error_rad": float(run[METRIC]),
                "none_rms_rad": none,
                "ratio": ratio,
                "voltage_chatter_v": chatter,
                "chattering": is_chattering(chatter),
                "true_plant_gain_margin_db": float(run["true_plant_gain_margin_db"]),
                "true_plant_phase_margin_deg": float(run["true_plant_phase_margin_deg"]),
                "loop_ok": bool(run["loop_ok"]),
            }
        )
        if (mode, src) == DEFAULT_COLUMN:
            default = rows[-1]
    if default is not None:
        cells += [
            f"{default['voltage_chatter_v']:.3f}",
            f"{default['true_plant_gain_margin_db']:.1f} dB / {default['true_plant_phase_margin_deg']:.1f} deg"
            + ("" if default["loop_ok"] else " (**not robust**)"),
        ]
    return "| " + " | ".join(cells) + " |", rows


def robustness_section(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Section 2: improvement vs none with a wrong controller model or a different plant friction."""
    modes = "none," + ",".join(dict.fromkeys(m for m, _ in ROBUST_COLUMNS))
    common = ["--grid", "compensation.u_hat_source=measured,command", "--compare", modes]
    # One sweep per parameter (the others at 1): the table reads one factor at a time.
    commands = []
    lines, rows = [], []
    cases: list[tuple[str, pd.DataFrame, dict[str, float]]] = []
    for name in NOMINAL_KEYS:
        key = f"nominal.{name}_factor"
        cmd, ctrl = sweep(f"robust-controller-{name}", ["--grid", _values(key, (*NOMINAL_FACTORS, 1.0)), *common])
        commands.append(cmd)
        if not cases:
            cases.append(("nominal", ctrl, {key: 1.0}))
        for fac in NOMINAL_FACTORS:
            cases.append((f"controller {name} x{fac}", ctrl, {key: fac}))
    f0 = base.friction
    plant_cases = (
        ("plant Fc, Fs x2", "plant-Fc-Fs", {"Fc": 2 * f0.Fc, "Fs": 2 * f0.Fs}),
        ("plant sigma0 x10", "plant-sigma0", {"sigma0": 10 * f0.sigma0, "sigma1": math.sqrt(10) * f0.sigma1}),
        ("plant vs / 2", "plant-vs", {"vs": 0.5 * f0.vs}),
    )
    for label, name, changes in plant_cases:
        plant_grids = [a for k, v in changes.items() for a in ("--grid", _values(PLANT_FRICTION + k, (v,)))]
        cmd, frame = sweep(name, [*plant_grids, *common])
        commands.append(cmd)
        cases.append((label, frame, {}))
    for label, frame, where in cases:
        line, case_rows = _robust_row(label, frame, where)
        lines.append(line)
        rows += case_rows
    head = ["case", "none RMS [rad]"] + [
        f"{m} (u_hat_source={s})" if m == "inverse_model" else m for m, s in ROBUST_COLUMNS
    ]
    head += ["default du [V]", "default vs the true plant: GM / PM"]
    table = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *lines]
    note = (
        "Cells: RMS(none) / RMS(mode) on `paper` (the sweeps' `ratio_vs_none`). 'controller X' = the controller's and "
        "no-load model's value of X is off by the factor (`nominal.X_factor`; the other factors 1), the plant is "
        "unchanged. 'plant ...' = the real friction differs from the defaults (`plant.friction.*`); lugre_feedforward "
        "and the reference keep believing the default friction, the non-model-based modes need no friction model. "
        f"`{CHATTER_MARK}`: chattering, RMS voltage step du > {CHATTER_LIMIT_V:g} V. The last two columns are the "
        "default's (inverse_model, u_hat_source=command): its RMS voltage step, and the whole-loop gain and phase "
        "margins of the loop it ran against the true plant (the drive; the controller's model is the one that is off); "
        "**not robust**: the guard found no filter and gain passing the whole +-20 % family check."
    )
    return _commands(commands) + "\n".join(table) + "\n\n" + note, rows


def gain_section(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Section 3: error vs Kp x_d across and beyond the paper's range, with the margin limit."""
    amp = base.reference.amplitude
    control = base.control
    limit = max_gain(base.nominal_drive, control)
    unstable = max_gain(base.nominal_drive, replace(control, min_gain_margin_db=0.0, min_phase_margin_deg=0.0))
    # Margins of 0 let the runs use the requested gain up to the stability limit (clamp only guards the
    # schedule), so the table shows what the margins prevent; beyond it the gain is clamped: not run here.
    # No plant family and no family margin: the whole-loop guard keeps the gain where the nominal loop is stable.
    options = ["--set", "control.min_gain_margin_db=0", "--set", "control.min_phase_margin_deg=0"]
    options += ["--set", "control.plant_error=0", "--set", "control.family_min_gain_margin_db=0"]
    options += ["--grid", _values("control.Kp_xd", KP_XD), "--compare", "none,inverse_model"]
    cmd, frame = sweep("gain", options)
    lines = [
        f"x_d = {amp:g} rad; margin limit (GM >= {control.min_gain_margin_db:g} dB, PM >= "
        f"{control.min_phase_margin_deg:g} deg): Kp = {limit:.3g} V/rad (Kp x_d = {limit * amp:.3g}); "
        f"stability limit: Kp = {unstable:.3g} V/rad (Kp x_d = {unstable * amp:.3g}).",
        "",
        "| Kp x_d [V] | Kp [V/rad] | margins | none RMS [rad] | inverse_model RMS [rad] | ratio |",
        "|---|---|---|---|---|---|",
    ]
    rows: list[dict[str, object]] = []
    ratios = with_ratio_vs_none(frame).set_index("point")["ratio_vs_none"]
    for point, runs in frame.groupby("point"):
        by_mode = runs.set_index("mode")
        kpxd = float(by_mode.loc["none", "control.Kp_xd"])
        kp = float(by_mode.loc["none", "kp_requested_v_per_rad"])
        if bool(by_mode.loc["none", "kp_clamped"]):
            rows.append({"kp_xd": kpxd, "kp": kp, "status": "unstable"})
            lines.append(f"| {kpxd:g} | {kp:.3g} | unstable | - | - | - |")
            continue
        status = "ok" if kp <= limit else "below margins"
        e_none = float(by_mode.loc["none", METRIC])
        e_inv = float(by_mode.loc["inverse_model", METRIC])
        ratio = float(ratios.get(point, math.nan))
        rows.append({"kp_xd": kpxd, "kp": kp, "status": status, "none_rms_rad": e_none, "inverse_rms_rad": e_inv})
        lines.append(f"| {kpxd:g} | {kp:.3g} | {status} | {e_none:.3e} | {e_inv:.3e} | {fmt_ratio(ratio)} |")
    lines += ["", "`unstable`: the requested gain is beyond the stability limit; the sweep clamped it (`kp_clamped`)."]
    return _commands([cmd]) + "\n".join(lines), rows


def _commands(commands: Sequence[str]) -> str:
    return "```\n" + "\n".join(commands) + "\n```\n\n"


#: Titles of the sections (bench_offline.py and readme_table.py use them as JSON keys).
ROBUSTNESS = "2. Robustness: wrong controller model, different plant friction (paper reference)"
GAIN = "3. Gain scheduling: error vs Kp x_d (paper reference)"
SECTIONS = ((ROBUSTNESS, robustness_section), (GAIN, gain_section))


def write_report(md: str, data: dict[str, Any], markdown: str | None, json_path: str | None) -> None:
    """Write the Markdown to ``markdown`` (default: stdout) and the numbers as JSON to ``json_path`` if given."""
    if markdown:
        Path(markdown).write_text(md, encoding="utf-8")
    else:
        print(md)
    if json_path:
        Path(json_path).write_text(json.dumps(data, indent=2, default=float) + "\n", encoding="utf-8")


Section = tuple[str, Callable[[Config], tuple[str, list[dict[str, object]]]]]


def run_sections(sections: Sequence[Section], made: str, doc: str | None, argv: list[str] | None) -> int:
    """Command line of a section script: run ``sections`` on the defaults, write their Markdown and JSON."""
    parser = argparse.ArgumentParser(description=doc)
    parser.add_argument("--json", help="write the tables' numbers as JSON")
    parser.add_argument("--markdown", help="write the Markdown sections to this file (default: stdout)")
    args = parser.parse_args(argv)
    data: dict[str, Any] = {}
    parts = []
    for title, fn in sections:
        t0 = time.perf_counter()
        text, rows = fn(Config())
        data[title] = rows
        parts.append(f"### {title}\n\n{made} ({time.perf_counter() - t0:.0f} s)\n\n{text}\n")
    write_report("\n".join(parts), data, args.markdown, args.json)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_sections(SECTIONS, "From these sweeps", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

"""Offline evidence: compensation per mode and scale, robustness, gain scheduling, engine speed.

Usage: ``python benchmarks/bench_offline.py [--json FILE] [--markdown FILE] [--quick]``

Every number comes from :func:`dc_servo_friction.core.engine.simulate` (deterministic), except
the speed section (wall time: medians of 5 runs). Writes a Markdown report; `make bench` puts it
into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dc_servo_friction.analysis.metrics import compute
from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.engine import RunResult, simulate, with_overrides
from dc_servo_friction.core.names import COMPENSATION_MODES
from dc_servo_friction.core.params import Config, FrictionParams
from dc_servo_friction.core.reference import SCALES
from dc_servo_friction.core.schedule import max_gain

MODES = COMPENSATION_MODES


def rms_error(result: RunResult) -> float:
    """RMS tracking error [rad]."""
    return compute(result.signals, result.config.analysis.stuck_velocity).rms_error_rad


def model_error(result: RunResult) -> float:
    """RMS error of the no-load model itself [rad] (the floor a perfect compensation reaches)."""
    s = result.signals
    return float(np.sqrt(np.mean((s["reference"] - s["model_theta"]) ** 2)))


def fmt_ratio(x: float) -> str:
    """Ratio with one decimal, or 'diverged'."""
    return f"{x:.1f}x" if math.isfinite(x) else "diverged"


def compensation_table(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Table 1: RMS / max error per mode for the paper reference and every scale."""
    rows: list[dict[str, object]] = []
    cases = [("paper", base.reference.amplitude)] + [("scales", a) for a in SCALES]
    lines = [
        "| reference | A [rad] | Kp [V/rad] | mode | RMS e [rad] | max e [rad] | RMS / A | vs none | "
        "excess over no-load model removed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, amp in cases:
        none_rms = math.nan
        for mode in MODES:
            cfg = with_overrides(base, compensation={"mode": mode}, reference={"amplitude": amp})
            res = simulate(cfg)
            m = compute(res.signals, cfg.analysis.stuck_velocity)
            floor = model_error(res)
            if mode == "none":
                none_rms = m.rms_error_rad
            # Share of the friction-induced excess error (none - model floor) that the mode removes.
            removed = (none_rms - m.rms_error_rad) / (none_rms - floor) if none_rms > floor else math.nan
            ratio = none_rms / m.rms_error_rad if m.rms_error_rad > 0 else math.inf
            rows.append(
                {
                    "reference": label,
                    "amplitude_rad": amp,
                    "mode": mode,
                    "kp": res.gain.kp,
                    "rms_error_rad": m.rms_error_rad,
                    "max_error_rad": m.max_error_rad,
                    "model_rms_error_rad": floor,
                    "ratio_vs_none": ratio,
                    "excess_removed": removed,
                }
            )
            lines.append(
                f"| {label} | {amp:g} | {res.gain.kp:.3g}{'*' if res.gain.clamped else ''} | {mode} | "
                f"{m.rms_error_rad:.3e} | {m.max_error_rad:.3e} | {m.rms_error_rad / amp:.3f} | {fmt_ratio(ratio)} | "
                f"{removed:.0%} |"
            )
    lines.append("")
    lines.append(
        "`*` gain clamped to the margin limit (GM >= 6 dB, PM >= 30 deg). 'excess removed' = "
        "(RMS_none - RMS_mode) / (RMS_none - RMS_no-load-model): 100 % means the drive tracks like the no-load model."
    )
    return "\n".join(lines), rows


ROBUST_MODES: tuple[tuple[str, dict[str, object]], ...] = (
    ("inverse_model", {"u_hat_source": "measured"}),
    ("inverse_model", {"u_hat_source": "command"}),
    ("lugre_feedforward", {}),
    ("model_following", {}),
)


def robustness_table(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Table 2: improvement vs none with a wrong controller model or a different plant friction."""
    f0 = base.friction
    cases: list[tuple[str, dict[str, object], FrictionParams | None]] = [("nominal", {}, None)]
    for name in ("R_A", "L_A", "K_phi", "J"):
        for fac in (0.8, 1.2):
            cases.append((f"controller {name} x{fac}", {f"{name}_factor": fac}, None))
    cases += [
        ("plant Fc, Fs x2", {}, replace(f0, Fc=2 * f0.Fc, Fs=2 * f0.Fs)),
        ("plant sigma0 x10", {}, replace(f0, sigma0=10 * f0.sigma0, sigma1=math.sqrt(10) * f0.sigma1)),
        ("plant vs / 2", {}, replace(f0, vs=0.5 * f0.vs)),
    ]
    head = ["case", "none RMS [rad]"] + [
        f"{m}{' (' + ', '.join(f'{k}={v}' for k, v in o.items()) + ')' if o else ''}" for m, o in ROBUST_MODES
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows: list[dict[str, object]] = []
    for label, nominal, plant in cases:
        cfg = with_overrides(base, nominal=nominal) if nominal else base
        none = rms_error(simulate(with_overrides(cfg, compensation={"mode": "none"}), plant_friction=plant))
        cells = [label, f"{none:.2e}"]
        for mode, extra in ROBUST_MODES:
            res = simulate(with_overrides(cfg, compensation={"mode": mode, **extra}), plant_friction=plant)
            e = rms_error(res)
            ratio = none / e if e > 0 else math.inf
            cells.append(fmt_ratio(ratio))
            rows.append(
                {"case": label, "mode": mode, **extra, "rms_error_rad": e, "none_rms_rad": none, "ratio": ratio}
            )
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "Cells: RMS(none) / RMS(mode) on `paper`. 'controller X' = the controller's and no-load model's value of X is "
        "off by the factor, the plant is unchanged. 'plant ...' = the real friction differs from the defaults; "
        "lugre_feedforward keeps believing the default friction, the non-model-based modes need no friction model."
    )
    return "\n".join(lines), rows


def gain_table(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Table 3: error vs Kp * x_d across and beyond the paper's range, with the margin limit."""
    amp = base.reference.amplitude
    cfg_none = base.control
    limit = max_gain(base.nominal_drive, cfg_none)
    unstable = max_gain(base.nominal_drive, replace(cfg_none, min_gain_margin_db=0.0, min_phase_margin_deg=0.0))
    lines = [
        f"x_d = {amp:g} rad; margin limit (GM >= {cfg_none.min_gain_margin_db:g} dB, PM >= "
        f"{cfg_none.min_phase_margin_deg:g} deg): Kp = {limit:.3g} V/rad (Kp x_d = {limit * amp:.3g}); "
        f"stability limit: Kp = {unstable:.3g} V/rad (Kp x_d = {unstable * amp:.3g}).",
        "",
        "| Kp x_d [V] | Kp [V/rad] | margins | none RMS [rad] | inverse_model RMS [rad] | ratio |",
        "|---|---|---|---|---|---|",
    ]
    rows: list[dict[str, object]] = []
    for kpxd in (0.03, 0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 1.0, 1.2, 1.5):
        kp = kpxd / amp
        over = kp > unstable
        status = "unstable" if over else ("ok" if kp <= limit else "below margins")
        ctrl = {"Kp_schedule": "fixed", "Kp": kp, "stability_policy": "clamp"}
        # Run at the requested gain even beyond the margins: clamp only guards the schedule, so use
        # margins of 0 (the stability limit) to let the table show what the margins prevent.
        ctrl.update(min_gain_margin_db=0.0, min_phase_margin_deg=0.0)
        if over:
            rows.append({"kp_xd": kpxd, "kp": kp, "status": status})
            lines.append(f"| {kpxd:g} | {kp:.3g} | {status} | - | - | - |")
            continue
        e_none = rms_error(simulate(with_overrides(base, control=ctrl, compensation={"mode": "none"})))
        e_inv = rms_error(simulate(with_overrides(base, control=ctrl, compensation={"mode": "inverse_model"})))
        rows.append({"kp_xd": kpxd, "kp": kp, "status": status, "none_rms_rad": e_none, "inverse_rms_rad": e_inv})
        ratio = e_none / e_inv if e_inv > 0 and math.isfinite(e_inv) else math.nan
        lines.append(f"| {kpxd:g} | {kp:.3g} | {status} | {e_none:.3e} | {e_inv:.3e} | {fmt_ratio(ratio)} |")
    return "\n".join(lines), rows


def model_following_table(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Table 1b: the model_following reading vs its Q time constant (its integral action 1/(2 tau))."""
    none = rms_error(simulate(with_overrides(base, compensation={"mode": "none"})))
    lines = [
        "| tau_q_model_following [s] | integral action 1/(2 tau) [1/s] | RMS e [rad] | vs none |",
        "|---|---|---|---|",
    ]
    rows: list[dict[str, object]] = []
    for tau in (0.5e-3, 1e-3, 2e-3, 5e-3, 10e-3, 20e-3, 50e-3, 100e-3):
        res = simulate(with_overrides(base, compensation={"mode": "model_following", "tau_q_model_following": tau}))
        e = rms_error(res)
        diverged = not math.isfinite(e) or e > 10 * none
        rows.append({"tau_s": tau, "rms_error_rad": e, "diverged": diverged})
        label = "diverged" if diverged else fmt_ratio(none / e)
        lines.append(f"| {tau:g} | {1 / (2 * tau):.0f} | {e:.3e} | {label} |")
    return "\n".join(lines), rows


def speed_section(base: Config, repeats: int = 5) -> tuple[str, dict[str, float]]:
    """Real-time factor of the engine (median of repeats) and cost of one drive period [us]."""
    out: dict[str, float] = {}
    lines = ["| what | median | runs |", "|---|---|---|"]
    for mode in ("none", base.compensation.mode):
        rtfs = [simulate(with_overrides(base, compensation={"mode": mode})).realtime_factor for _ in range(repeats)]
        out[f"rtf_{mode}"] = statistics.median(rtfs)
        lines.append(
            f"| engine real-time factor, paper, {mode} (drive + model + controller) | "
            f"{statistics.median(rtfs):.0f}x | {', '.join(f'{x:.0f}' for x in rtfs)} |"
        )
    drive = DcDrive(base.drive, base.friction, base.control.dt_s)
    costs = []
    for _ in range(repeats):
        n = 20000
        t0 = time.perf_counter()
        for k in range(n):
            drive.step(0.5 if (k // 500) % 2 else -0.5)
        costs.append((time.perf_counter() - t0) / n * 1e6)
    out["drive_period_us"] = statistics.median(costs)
    lines.append(
        f"| one drive period ({base.drive.substeps} LuGre sub-steps) | {statistics.median(costs):.1f} us | "
        f"{', '.join(f'{x:.1f}' for x in costs)} |"
    )
    return "\n".join(lines), out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", help="write all numbers as JSON")
    parser.add_argument("--markdown", help="write the Markdown sections to this file (default: stdout)")
    args = parser.parse_args(argv)
    base = Config()
    sections = []
    data: dict[str, object] = {"python": sys.version.split()[0], "machine": platform.machine()}
    for title, fn in (
        ("1. Compensation per mode and scale (offline engine)", compensation_table),
        ("1b. The model_following reading vs its Q filter", model_following_table),
        ("2. Robustness: wrong controller model, different plant friction (paper reference)", robustness_table),
        ("3. Gain scheduling: error vs Kp x_d (paper reference)", gain_table),
    ):
        t0 = time.perf_counter()
        print(f"[bench_offline] {title} ...", file=sys.stderr, flush=True)
        text, rows = fn(base)
        data[title] = rows
        cmd = "python benchmarks/bench_offline.py"
        sections.append(f"### {title}\n\n`{cmd}` ({time.perf_counter() - t0:.0f} s)\n\n{text}\n")
    print("[bench_offline] engine speed ...", file=sys.stderr, flush=True)
    text, speed = speed_section(base)
    data["speed"] = speed
    sections.append(f"### 5. Offline engine speed (median of 5)\n\n`python benchmarks/bench_offline.py`\n\n{text}\n")
    md = "\n".join(sections)
    if args.markdown:
        Path(args.markdown).write_text(md, encoding="utf-8")
    else:
        print(md)
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=2, default=float) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())

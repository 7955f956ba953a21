"""Offline evidence: compensation per mode and scale, robustness, gain scheduling, engine speed.

Usage: ``python benchmarks/bench_offline.py [--json FILE] [--markdown FILE]``

Every number comes from :func:`dc_servo_friction.core.engine.simulate` (deterministic), except
the speed section (wall time: medians of 5 runs). The robustness and gain-scheduling sections are
made from `dc-servo sweep` tables (benchmarks/bench_tables.py; the commands head each table).
Writes a Markdown report; `make bench` puts it into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time

import bench_tables
import numpy as np
from bench_map import CHATTER_NOTE
from bench_map import SECTIONS as MAP_SECTIONS
from bench_tables import CHATTER_MARK, fmt_ratio, write_report
from bench_tables import SECTIONS as SWEEP_SECTIONS

from dc_servo_friction.analysis.metrics import compute
from dc_servo_friction.core.drive import DcDrive
from dc_servo_friction.core.engine import RunResult, simulate, with_overrides
from dc_servo_friction.core.names import COMPENSATION_MODES
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import SCALES

MODES = COMPENSATION_MODES


def rms_error(result: RunResult) -> float:
    """RMS tracking error [rad]."""
    return compute(result.signals, result.config.analysis.stuck_velocity).rms_error_rad


def model_error(result: RunResult) -> float:
    """RMS error of the no-load model itself [rad] (the floor a perfect compensation reaches)."""
    s = result.signals
    return float(np.sqrt(np.mean((s["reference"] - s["model_theta"]) ** 2)))


def compensation_table(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Table 1: RMS / max error per mode for the paper reference and every scale."""
    rows: list[dict[str, object]] = []
    cases = [("paper", base.reference.amplitude)] + [("scales", a) for a in SCALES]
    lines = [
        "| reference | A [rad] | Kp [V/rad] | tau_q [ms] | mode | RMS e [rad] | max e [rad] | RMS / A | vs none | "
        "du [V] | excess over no-load model removed |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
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
                    "tau_q_s": res.gain.tau_q,
                    "voltage_chatter_v": m.voltage_chatter_v,
                    "chattering": m.chattering,
                    "model_deviation_rms_rad": m.model_rms_error_rad,
                    "model_deviation_max_rad": m.model_max_error_rad,
                    "loop_ok": res.gain.loop.ok if res.gain.loop is not None else None,
                }
            )
            tau = f"{res.gain.tau_q * 1e3:.3g}" if math.isfinite(res.gain.tau_q) else "-"
            lines.append(
                f"| {label} | {amp:g} | {res.gain.kp:.3g}{'*' if res.gain.clamped else ''} | {tau} | {mode} | "
                f"{m.rms_error_rad:.3e} | {m.max_error_rad:.3e} | {m.rms_error_rad / amp:.3f} | "
                f"{fmt_ratio(ratio)}{CHATTER_MARK if m.chattering else ''} | {m.voltage_chatter_v:.3f} | "
                f"{removed:.0%} |"
            )
    lines.append("")
    lines.append(
        "`*` gain clamped to the margin limit (GM >= 6 dB, PM >= 30 deg) or by the whole-loop guard. tau_q: the Q "
        "filter the run used (after the guard). 'excess removed' = "
        "(RMS_none - RMS_mode) / (RMS_none - RMS_no-load-model): 100 % means the drive tracks like the no-load model. "
        "du: RMS of the sample-to-sample voltage step; " + CHATTER_NOTE
    )
    return "\n".join(lines), rows


def model_following_table(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Table 1b: the model_following reading vs its Q time constant (its integral action 1/(2 tau))."""
    none = rms_error(simulate(with_overrides(base, compensation={"mode": "none"})))
    lines = [
        "| tau_q_model_following [s] | integral action 1/(2 tau) [1/s] | tau_q run [s] | RMS e [rad] | vs none |",
        "|---|---|---|---|---|",
    ]
    rows: list[dict[str, object]] = []
    for tau in (0.5e-3, 1e-3, 2e-3, 5e-3, 10e-3, 20e-3, 50e-3, 100e-3):
        res = simulate(with_overrides(base, compensation={"mode": "model_following", "tau_q_model_following": tau}))
        e = rms_error(res)
        diverged = not math.isfinite(e) or e > 10 * none
        robust = res.gain.loop.ok if res.gain.loop is not None else None
        rows.append(
            {"tau_s": tau, "tau_q_used_s": res.gain.tau_q, "robust": robust, "rms_error_rad": e, "diverged": diverged}
        )
        label = "diverged" if diverged else fmt_ratio(none / e)
        flag = "" if robust else " (**not robust**)"
        lines.append(f"| {tau:g} | {1 / (2 * tau):.0f} | {res.gain.tau_q:.3g}{flag} | {e:.3e} | {label} |")
    lines += [
        "",
        "tau_q run: the Q filter after the whole-loop guard; **not robust**: no filter and gain passed the whole "
        "+-20 % family check, the run is stable on the nominal and true plant only.",
    ]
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
    parser.add_argument("--workers", type=int, default=0, help="worker processes of the sweeps (default: every core)")
    args = parser.parse_args(argv)
    bench_tables.WORKERS = args.workers
    base = Config()
    sections = []
    data: dict[str, object] = {"python": sys.version.split()[0], "machine": platform.machine()}
    own = (
        ("1. Compensation per mode and scale (offline engine)", compensation_table),
        ("1b. The model_following reading vs its Q filter", model_following_table),
    )
    for title, fn in (*own, *SWEEP_SECTIONS, *MAP_SECTIONS):
        t0 = time.perf_counter()
        print(f"[bench_offline] {title} ...", file=sys.stderr, flush=True)
        text, rows = fn(base)
        data[title] = rows
        # The sweep sections print their own commands (`dc-servo sweep ...`) above their tables.
        made = "`python benchmarks/bench_offline.py`" if (title, fn) in (*own, *MAP_SECTIONS) else "From these sweeps"
        sections.append(f"### {title}\n\n{made} ({time.perf_counter() - t0:.0f} s)\n\n{text}\n")
    print("[bench_offline] engine speed ...", file=sys.stderr, flush=True)
    text, speed = speed_section(base)
    data["speed"] = speed
    sections.append(f"### 5. Offline engine speed (median of 5)\n\n`python benchmarks/bench_offline.py`\n\n{text}\n")
    write_report("\n".join(sections), data, args.markdown, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""BENCHMARKS.md sections 8-11: the default per rate, its whole-loop margins, the operating map, sub-steps.

Usage: ``python benchmarks/bench_map.py [--json FILE] [--markdown FILE]``

Every number comes from :func:`dc_servo_friction.core.engine.simulate` and the whole-loop check
(:mod:`dc_servo_friction.core.loop`) with the guard applied (``control.stability_policy = clamp``), all
deterministic. bench_offline.py puts the sections into its report.
"""

from __future__ import annotations

import math
import sys

from bench_tables import CHATTER_MARK, fmt_ratio, run_sections

from dc_servo_friction.analysis.metrics import CHATTER_LIMIT_V, compute
from dc_servo_friction.core.engine import gain_for, simulate, with_overrides
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schedule import GainDecision

#: The control rates of the map and the margins table [Hz].
RATES_HZ = (500.0, 1000.0, 2000.0, 4000.0)
#: Configured Q filter time constants of the map [s] (the guard may run a slower one).
TAU_Q_S = (0.5e-3, 1.0e-3, 1.5e-3, 2.2e-3, 3.0e-3, 5.0e-3)
#: Lead factors of the map: the paper's eq. 10 (0) and the default (1).
LEAD_FACTORS = (0.0, 1.0)
#: Amplitudes of the map [rad] (the paper shape at its frequency).
AMPLITUDES_RAD = (1.0e-4, 1.0e-3, 1.0e-2)
#: Plant sub-steps per period of the convergence study; the last is the reference.
SUBSTEPS = (1, 2, 5, 10, 20, 50, 100, 200)
CHATTER_NOTE = f"`{CHATTER_MARK}`: chattering, RMS voltage step du > {CHATTER_LIMIT_V:g} V: not a clean improvement."


def _rms(cfg: Config) -> tuple[float, float, GainDecision]:
    """(RMS error [rad], RMS voltage step [V], gain decision) of one run."""
    res = simulate(cfg)
    m = compute(res.signals, cfg.analysis.stuck_velocity)
    return m.rms_error_rad, m.voltage_chatter_v, res.gain


def margins_section(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Worst-case whole-loop margins over the plant family for the default, per rate (the guarded decision)."""
    lines = [
        "| rate [Hz] | Kp [V/rad] | tau_q [ms] | nominal GM / PM | presliding GM | worst GM (case) | "
        "worst PM (case) | guard |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rows: list[dict[str, object]] = []
    for rate in RATES_HZ:
        d = gain_for(with_overrides(base, control={"rate_hz": rate}))
        loop = d.loop
        if loop is None:
            continue
        nom, pre = loop.cases[0], loop.case("nominal", "presliding")
        gm, pm = loop.worst_gain_margin, loop.worst_phase_margin
        rows.append({"rate_hz": rate, "kp": d.kp, "tau_q_s": d.tau_q, "guard_note": d.guard_note, **loop.as_dict()})
        pre_gm = f"{pre.gain_margin_db:.1f} dB" if pre is not None else "-"
        lines.append(
            f"| {rate:g} | {d.kp:.4g} | {d.tau_q * 1e3:.3g} | "
            f"{nom.gain_margin_db:.1f} dB / {nom.phase_margin_deg:.1f} deg | {pre_gm} | "
            f"{gm.gain_margin_db:.1f} dB ({gm.plant}, {gm.regime}) | "
            f"{pm.phase_margin_deg:.1f} deg ({pm.plant}, {pm.regime}) | "
            f"{'clamped' if d.guard_note else 'as configured'}{'' if loop.ok else ', **not robust**'} |"
        )
    lines += [
        "",
        f"The default (`inverse_model`, scheduled Kp at the paper's amplitude). Family: every corner of "
        f"+-{100 * base.control.plant_error:g} % on R_A, L_A, K_phi, J around the nominal model, each free and in "
        "presliding (the bristle spring sigma0 at rest). The guard requires the nominal model's GM / PM "
        f"(>= {base.control.min_gain_margin_db:g} dB / {base.control.min_phase_margin_deg:g} deg) and, for every "
        f"other case, stability with GM >= {base.control.family_min_gain_margin_db:g} dB; phase margins of those "
        "cases are reported, not required (around the observer's slow pole they are small and say little).",
    ]
    return "\n".join(lines), rows


def rates_section(base: Config) -> tuple[str, list[dict[str, object]]]:
    """The default on the paper reference at every rate, with friction and without (the guard applied)."""
    lines = [
        "| rate [Hz] | friction | none RMS [rad] | default RMS [rad] | vs none | du [V] | Kp [V/rad] | tau_q [ms] | "
        "guard |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows: list[dict[str, object]] = []
    for rate in RATES_HZ:
        for friction in (True, False):
            cfg = with_overrides(base, control={"rate_hz": rate}, friction={"enabled": friction})
            none = _rms(with_overrides(cfg, compensation={"mode": "none"}))[0]
            rms, du, gain = _rms(cfg)
            ratio = none / rms if rms > 0.0 else math.nan
            robust = gain.loop.ok if gain.loop is not None else None
            rows.append(
                {
                    "rate_hz": rate,
                    "friction": friction,
                    "none_rms_rad": none,
                    "rms_error_rad": rms,
                    "ratio_vs_none": ratio,
                    "voltage_chatter_v": du,
                    "chattering": du > CHATTER_LIMIT_V,
                    "kp": gain.kp,
                    "tau_q_s": gain.tau_q,
                    "robust": robust,
                    "guard_note": gain.guard_note,
                }
            )
            guard = ("clamped" if gain.guard_note else "as configured") + ("" if robust else ", **not robust**")
            lines.append(
                f"| {rate:g} | {'on' if friction else 'off'} | {none:.3e} | {rms:.3e} | "
                f"{fmt_ratio(ratio)}{CHATTER_MARK if du > CHATTER_LIMIT_V else ''} | {du:.3f} | {gain.kp:.4g} | "
                f"{gain.tau_q * 1e3:.3g} | {guard} |"
            )
    lines += [
        "",
        "The default configuration with only `control.rate_hz` (and `friction.enabled`) changed. " + CHATTER_NOTE,
    ]
    return "\n".join(lines), rows


def operating_map(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Gain vs none and chatter over rate x lead x configured tau_q x amplitude, the guard applied."""
    rows: list[dict[str, object]] = []
    head = ["rate [Hz]", "lead_factor", "tau_q [ms]"]
    head += [f"A = {a:g} rad: gain, du [V], Kp" for a in AMPLITUDES_RAD]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for rate in RATES_HZ:
        at_rate = with_overrides(base, control={"rate_hz": rate})
        none = {
            a: _rms(with_overrides(at_rate, reference={"amplitude": a}, compensation={"mode": "none"}))[0]
            for a in AMPLITUDES_RAD
        }
        for lead in LEAD_FACTORS:
            for tau in TAU_Q_S:
                cells = [f"{rate:g}", f"{lead:g}", f"{tau * 1e3:g}"]
                for a in AMPLITUDES_RAD:
                    cfg = with_overrides(
                        at_rate, reference={"amplitude": a}, compensation={"tau_q": tau, "lead_factor": lead}
                    )
                    rms, du, gain = _rms(cfg)
                    ratio = none[a] / rms if rms > 0.0 else math.nan
                    used = gain.tau_q
                    kp = gain.kp
                    chattering = du > CHATTER_LIMIT_V
                    robust = gain.loop.ok if gain.loop is not None else None
                    rows.append(
                        {
                            "rate_hz": rate,
                            "lead_factor": lead,
                            "tau_q_s": tau,
                            "amplitude_rad": a,
                            "kp": kp,
                            "tau_q_used_s": used,
                            "robust": robust,
                            "ratio_vs_none": ratio,
                            "voltage_chatter_v": du,
                            "chattering": chattering,
                        }
                    )
                    moved = f", guard {used * 1e3:.3g} ms" if not math.isclose(used, tau) else ""
                    mark = CHATTER_MARK if chattering else ""
                    flag = "" if robust else " **not robust**"
                    cells.append(f"{fmt_ratio(ratio)}{mark}, {du:.3f}, {kp:.3g}{moved}{flag}")
                lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Cells: RMS(none) / RMS(inverse_model) on the paper shape at that amplitude, the RMS voltage step du and "
        "the Kp run, with `control.stability_policy = clamp`: 'guard X ms' where the whole-loop check moved the Q "
        "filter to X ms (it may lower Kp too); **not robust**: no slower filter and lower Kp passed the whole "
        "check, the run is stable on the nominal and true plant only. " + CHATTER_NOTE,
    ]
    return "\n".join(lines), rows


def substeps_study(base: Config) -> tuple[str, list[dict[str, object]]]:
    """Convergence of the paper result in the plant's sub-steps per period; the finest is the reference."""
    runs = {}
    for n in SUBSTEPS:
        at = with_overrides(base, drive={"substeps": n})
        none = _rms(with_overrides(at, compensation={"mode": "none"}))[0]
        runs[n] = (none, _rms(at)[0])
    ref_none, ref_comp = runs[SUBSTEPS[-1]]
    lines = [
        f"| substeps | none RMS [rad] | {base.compensation.mode} RMS [rad] | error vs {SUBSTEPS[-1]} sub-steps "
        "| vs none | vs none, error vs converged |",
        "|---|---|---|---|---|---|",
    ]
    rows: list[dict[str, object]] = []
    for n in SUBSTEPS:
        none, comp = runs[n]
        err = comp / ref_comp - 1.0
        ratio_err = (none / comp) / (ref_none / ref_comp) - 1.0
        rows.append(
            {
                "substeps": n,
                "none_rms_rad": none,
                "rms_error_rad": comp,
                "relative_error": err,
                "ratio_error": ratio_err,
            }
        )
        mark = " (default)" if n == base.drive.substeps else ""
        lines.append(
            f"| {n}{mark} | {none:.4e} | {comp:.4e} | {err:+.2%} | {fmt_ratio(none / comp)} | {ratio_err:+.2%} |"
        )
    return "\n".join(lines), rows


SECTIONS = (
    ("8. The default at every rate (paper reference)", rates_section),
    ("9. Whole-loop margins of the default per rate (nominal, presliding, +-20 % family)", margins_section),
    ("10. Operating map: rate x lead x tau_q x amplitude (inverse_model, guarded)", operating_map),
    ("11. Plant sub-steps: convergence of the paper result", substeps_study),
)


def main(argv: list[str] | None = None) -> int:
    return run_sections(SECTIONS, "`python benchmarks/bench_map.py`", __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())

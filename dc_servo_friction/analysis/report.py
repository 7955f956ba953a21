"""Analysis of recorded runs: per-bag metrics, loop timing, and a comparison table (no rclpy).

`dc-servo analyze` and `dc-servo run` call :func:`analyze_bags` and print :func:`format_report`.
Tracking metrics come from :func:`dc_servo_friction.analysis.metrics.compute` on the signals
aligned by header stamp (:func:`dc_servo_friction.bag.align.read_bag`). Loop timing comes from
two independent sources:

* the bag itself: the recorder's receive time of ``drive/state`` gives the achieved sample rate,
  and the receive time of the ``drive/command`` answering the same stamp minus that of the state
  gives the state-to-command latency as the recorder saw it (missing and late commands counted);
* the ``diagnostics`` topic: every numeric key/value pair each node publishes is summarised
  (last, min, max); keys that name a rate, misses or latency are shown in the text report.

Offline-engine bags have neither (their log time is the stamp); their loop statistics are None.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dc_servo_friction.analysis.diagnostics import (
    KeyStats,
    cpu_by_process,
    diagnostics_summary,
    drive_median,
    drive_values,
    node_medians,
    process_nodes,
)
from dc_servo_friction.analysis.metrics import CHATTER_LIMIT_V, CHATTER_STEP_V, Metrics, compute, ratio_vs_none
from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.bag.reader import resolve_bags
from dc_servo_friction.bag.run_data import RunData
from dc_servo_friction.core.schema import SPECS
from dc_servo_friction.core.timing import IN_TIME_OK, REMEDIES, in_time_fraction


@dataclass(frozen=True)
class LoopStats:
    """Loop timing of a ROS run.

    Attributes:
        achieved_rate_hz: Samples per second of wall time, from drive/state receive times [Hz] (lock-step:
            the median of the drive's diagnostics windows, as the bag logs on simulation time there).
        nominal_rate_hz: control.rate_hz of the run [Hz].
        interval_p50_ms: Median receive interval of drive/state [ms].
        interval_p99_ms: 99th percentile of that interval [ms].
        interval_max_ms: Largest receive interval [ms].
        latency_p50_ms: Median state-to-command latency seen by the recorder [ms] (lock-step: the
            percentiles are those of the drive's per-window median command latency).
        latency_p90_ms: 90th percentile of that latency [ms].
        latency_p99_ms: 99th percentile [ms].
        latency_max_ms: Largest latency [ms].
        missing_commands: drive/state samples without a drive/command of the same stamp.
        late_commands: Commands received more than one period after their state (real-time runs;
            -1 otherwise: a lock-step loop has no deadline).
        in_time_fraction: Share of the drive's periods whose applied command answered the previous
            sample (core.timing.in_time_fraction of its tick counters, as of its last diagnostics
            status); NaN without the drive's diagnostics.
        skipped_periods: Periods the real-time drive skipped to stay aligned (its last status; -1 without).
        degraded_periods: Periods the real-time drive applied 0 V because too few commands were in time
            (``timing.min_in_time``, core.lateness; its last status; -1 without).
        cpu_us_per_sample: Per node (status name), its process's CPU time per sample [us]: the median
            over its diagnostics windows (each window's CPU time over the samples it handled).
        process_nodes: Per node hosted with others (composed), the nodes of its process, space-separated:
            their ``cpu_us_per_sample`` is that one process's.
        diagnostics: Per node (status name), numeric key -> :class:`KeyStats`.
        diagnostics_messages: Number of diagnostics statuses in the bag.
        worst_level: Highest diagnostics level seen (0 OK, 1 WARN, 2 ERROR, 3 STALE; -1 none).
    """

    achieved_rate_hz: float
    nominal_rate_hz: float
    interval_p50_ms: float
    interval_p99_ms: float
    interval_max_ms: float
    latency_p50_ms: float
    latency_p90_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    missing_commands: int
    late_commands: int
    in_time_fraction: float = math.nan
    skipped_periods: int = -1
    degraded_periods: int = -1
    cpu_us_per_sample: dict[str, float] = field(default_factory=dict)
    process_nodes: dict[str, str] = field(default_factory=dict)
    diagnostics: dict[str, dict[str, KeyStats]] = field(default_factory=dict)
    diagnostics_messages: int = 0
    worst_level: int = -1

    def as_dict(self) -> dict[str, Any]:
        """Plain dict for JSON."""
        out: dict[str, Any] = {k: v for k, v in self.__dict__.items() if k != "diagnostics"}
        out["diagnostics"] = {
            node: {key: stats.__dict__ for key, stats in keys.items()} for node, keys in self.diagnostics.items()
        }
        return out


@dataclass
class BagReport:
    """Analysis of one bag.

    Attributes:
        path: The bag.
        label: Short name: the compensation mode, or the bag's directory name.
        compensation_mode: From the bag's custom_data ("unknown" if absent).
        timing_mode: ``offline``, ``lockstep``, ``realtime`` or ``unknown``.
        reference: reference.* parameters of the run ({} if unknown).
        kp_v_per_rad: P gain used [V/rad] (NaN if unknown).
        metrics: Tracking metrics.
        loop: Loop timing (None for offline bags and bags without timing information).
        counts: Messages per contract topic.
        truncated: True if the recording did not finish.
        warnings: Notes from reading the bag.
        ratio_rms: RMS error of the ``none`` bag / this bag's (NaN without a baseline).
        ratio_max: Max error of the ``none`` bag / this bag's.
    """

    path: str
    label: str
    compensation_mode: str
    timing_mode: str
    reference: dict[str, Any]
    kp_v_per_rad: float
    metrics: Metrics
    loop: LoopStats | None
    counts: dict[str, int]
    truncated: bool = False
    warnings: list[str] = field(default_factory=list)
    ratio_rms: float = math.nan
    ratio_max: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        """Plain dict for JSON (NaN kept as NaN; :func:`dc_servo_friction.strictjson.strict` makes it null)."""
        return {
            "bag": self.path,
            "label": self.label,
            "compensation_mode": self.compensation_mode,
            "timing_mode": self.timing_mode,
            "reference": self.reference,
            "kp_v_per_rad": self.kp_v_per_rad,
            **self.metrics.as_dict(),
            "improvement_rms_vs_none": self.ratio_rms,
            "improvement_max_vs_none": self.ratio_max,
            "loop": self.loop.as_dict() if self.loop is not None else None,
            "counts": self.counts,
            "truncated": self.truncated,
            "warnings": self.warnings,
        }


def _pct(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) if x.size else math.nan


def loop_statistics(run: RunData, nominal_rate_hz: float) -> LoopStats | None:
    """Loop timing from the bag's receive times and diagnostics (None for offline bags)."""
    if run.timing_mode == "offline" or ("drive/state" not in run.receive_ns and not run.diagnostics):
        return None
    state = run.receive_ns.get("drive/state", np.empty(0, dtype=np.int64))
    command = run.receive_ns.get("drive/command", np.full(state.size, -1, dtype=np.int64))
    have_state = state >= 0
    rs = state[have_state]
    intervals = np.diff(rs) * 1.0e-6 if rs.size > 1 else np.empty(0)
    span_s = (rs[-1] - rs[0]) * 1.0e-9 if rs.size > 1 else 0.0
    rate = (rs.size - 1) / span_s if span_s > 0 else math.nan
    both = have_state & (command >= 0)
    latency = (command[both] - state[both]) * 1.0e-6
    if run.timing_mode == "lockstep":
        # A lock-step bag logs on simulation time (the recorder follows /clock): its receive times give the
        # sample rate, not the loop's pace. The drive's diagnostics give that, measured on its own clock.
        rate, intervals = drive_median(run, "achieved_rate_hz"), np.empty(0)
        latency = np.array([v * 1.0e-3 for v in drive_values(run, "command_latency_p50_us")])
    period_ms = 1.0e3 / nominal_rate_hz if nominal_rate_hz > 0 else math.inf
    levels = [d.level for d in run.diagnostics]
    diagnostics = diagnostics_summary(run)
    drive = next((keys for node, keys in diagnostics.items() if node.rsplit("/", 1)[-1] == "drive"), {})
    return LoopStats(
        achieved_rate_hz=rate,
        nominal_rate_hz=nominal_rate_hz,
        interval_p50_ms=_pct(intervals, 50),
        interval_p99_ms=_pct(intervals, 99),
        interval_max_ms=float(intervals.max()) if intervals.size else math.nan,
        latency_p50_ms=_pct(latency, 50),
        latency_p90_ms=_pct(latency, 90),
        latency_p99_ms=_pct(latency, 99),
        latency_max_ms=float(latency.max()) if latency.size else math.nan,
        missing_commands=int((have_state & (command < 0)).sum()),
        late_commands=int((latency > period_ms).sum()) if run.timing_mode == "realtime" else -1,
        in_time_fraction=in_time_fraction({k: v.last for k, v in drive.items()}),
        skipped_periods=int(drive["skipped_periods"].last) if "skipped_periods" in drive else -1,
        degraded_periods=int(drive["degraded_ticks"].last) if "degraded_ticks" in drive else -1,
        cpu_us_per_sample=node_medians(run, "cpu_us_per_sample"),
        process_nodes=process_nodes(run),
        diagnostics=diagnostics,
        diagnostics_messages=len(run.diagnostics),
        worst_level=max(levels) if levels else -1,
    )


def trim_to_reference(run: RunData) -> RunData:
    """The samples from the first to the last reference sample (the experiment proper).

    A ROS run's drive keeps sampling, at rest on the last reference value, until it is stopped after
    the reference ended; those samples are not part of the experiment. A note says how many were cut.
    """
    ref = run.signals.get("reference")
    if ref is None or run.stamp_ns.size == 0:
        return run
    have = np.flatnonzero(np.isfinite(ref))
    if have.size == 0:
        return run
    keep = np.zeros(run.stamp_ns.size, dtype=bool)
    keep[have[0] : have[-1] + 1] = True
    cut = int(run.stamp_ns.size - keep.sum())
    if cut == 0:
        return run
    out = run.select(keep)
    out.warnings.append(f"{cut} drive samples outside the reference's time span are not analysed")
    return out


def analyze_run(run: RunData) -> BagReport:
    """Metrics and loop statistics of one bag read by :func:`read_bag` (see :func:`trim_to_reference`)."""
    cfg = run.config()
    stuck = cfg.analysis.stuck_velocity if cfg is not None else float(SPECS["analysis.stuck_velocity"].default)  # type: ignore[arg-type]
    sig = run.signals
    needed = ("reference", "reference_velocity", "theta", "omega")
    nan = np.full(run.stamp_ns.size, math.nan)
    signals = {k: sig.get(k, nan) for k in needed}
    signals.update({k: v for k, v in sig.items() if k not in needed})
    metrics = compute(
        signals,
        stuck,
        voltage_limit=cfg.drive.voltage_limit if cfg is not None else None,
        current_limit=cfg.drive.current_limit if cfg is not None else None,
        dt_s=run.period_s,
    )
    gain = run.custom_json("gain")
    kp = float(gain["kp"]) if isinstance(gain, dict) and "kp" in gain else math.nan
    mode = run.custom_data.get("compensation_mode", "unknown")
    reference = run.custom_json("reference")
    rate = cfg.control.rate_hz if cfg is not None else (1.0 / run.period_s if run.period_s > 0 else math.nan)
    warnings = list(run.warnings)
    for key, what in (
        (
            "recorder_missing_samples",
            "samples missing from the recorded streams (gaps in the sample stamps: periods the publisher "
            "skipped, or messages lost in transport)",
        ),
        ("recorder_dropped", "messages dropped from the recorder's full queue"),
    ):
        count = run.custom_data.get(key, "0")
        if count not in ("", "0"):
            warnings.append(f"{count} {what}")
    return BagReport(
        path=str(run.path),
        label=mode if mode != "unknown" else run.path.name,
        compensation_mode=mode,
        timing_mode=run.timing_mode,
        reference=reference if isinstance(reference, dict) else {},
        kp_v_per_rad=kp,
        metrics=metrics,
        loop=loop_statistics(run, rate),
        counts=dict(run.counts),
        truncated=run.truncated,
        warnings=warnings,
    )


def set_baseline(reports: Sequence[BagReport]) -> BagReport | None:
    """Fill the improvement ratios of every report against the ``none`` bag.

    The baseline is the first ``none`` bag with the same reference as the report if there is one,
    else the first ``none`` bag. Returns the baseline used for the first report (None if no bag
    ran without compensation).
    """
    nones = [r for r in reports if r.compensation_mode == "none"]
    if not nones:
        return None
    for r in reports:
        base = next((b for b in nones if b.reference == r.reference), nones[0])
        m, bm = r.metrics, base.metrics
        r.ratio_rms = ratio_vs_none(bm.rms_error_rad, m.rms_error_rad)
        r.ratio_max = ratio_vs_none(bm.max_error_rad, m.max_error_rad)
    return nones[0]


def analyze_bags(
    paths: Sequence[str],
    *,
    allow_truncated: bool = False,
    namespace: str | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> tuple[list[BagReport], list[RunData]]:
    """Read and analyse bags; ratios against the ``none`` bag are filled in.

    Args:
        paths: Bags, storage files, run directories or directories of bags; each is expanded to
            its bags by :func:`~dc_servo_friction.bag.reader.resolve_bags`.
        allow_truncated: Analyse what an unfinished recording holds instead of refusing it.
        namespace: Namespace of the contract topics (default: the only one present).
        progress: Called with (bag, fraction read).

    Raises:
        BagError: A bag cannot be read (one-line message).
    """
    runs: list[RunData] = []
    for path in [bag for given in paths for bag in resolve_bags(given)]:
        cb = (lambda f, p=str(path): progress(p, f)) if progress is not None else None
        runs.append(
            read_bag(
                path,
                namespace=namespace,
                allow_truncated=allow_truncated,
                require=("reference", "drive/state"),
                progress=cb,
            )
        )
    runs = [trim_to_reference(run) for run in runs]
    reports = [analyze_run(run) for run in runs]
    set_baseline(reports)
    return reports, runs


def _fmt(x: float, spec: str = ".3e") -> str:
    return "-" if not math.isfinite(x) else format(x, spec)


def _ratio(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.1f}x"


def _timing_keys(keys: dict[str, KeyStats]) -> list[str]:
    words = ("rate", "miss", "latency", "jitter", "overrun", "stale", "reject", "drop")
    return [k for k in keys if any(w in k.lower() for w in words)]


def format_bag(r: BagReport) -> str:
    """Multi-line text report of one bag."""
    m = r.metrics
    ref = r.reference
    ref_text = f"{ref.get('name', '?')} A = {ref.get('amplitude', math.nan):g} rad" if ref else "unknown"
    lines = [
        f"{r.path}: mode {r.compensation_mode}, timing {r.timing_mode}, reference {ref_text}, "
        f"Kp {_fmt(r.kp_v_per_rad, '.4g')} V/rad, {m.samples} samples ({_fmt(m.duration_s, '.3f')} s)"
        + (" [TRUNCATED]" if r.truncated else ""),
        f"  tracking error   RMS {_fmt(m.rms_error_rad)} rad   max {_fmt(m.max_error_rad)} rad   "
        f"final {_fmt(m.final_error_rad)} rad",
        f"  vs no-load model RMS {_fmt(m.model_rms_error_rad)} rad   max {_fmt(m.model_max_error_rad)} rad   "
        f"(model's own tracking RMS {_fmt(m.model_tracking_rms_rad)} rad)",
        f"  stuck            {_fmt(m.stuck_time_s, '.4f')} s ({_fmt(100 * m.stuck_fraction, '.1f')} %)   "
        f"saturated {_fmt(m.saturated_time_s, '.4f')} s ({_fmt(100 * m.saturated_fraction, '.1f')} %)",
        f"  effort           u_comp RMS {_fmt(m.compensation_rms_v)} V   max {_fmt(m.compensation_max_v)} V   "
        f"u_A RMS {_fmt(m.voltage_rms_v)} V   max {_fmt(m.voltage_max_v)} V",
        f"  chatter          du RMS {_fmt(m.voltage_chatter_v, '.3g')} V   "
        f"|du| > {CHATTER_STEP_V:g} V in {_fmt(100 * m.voltage_chatter_fraction, '.1f')} % of steps"
        + ("   CHATTERING" if m.chattering else ""),
    ]
    if math.isfinite(r.ratio_rms):
        lines.append(f"  vs none          RMS {_ratio(r.ratio_rms)}   max {_ratio(r.ratio_max)}")
    loop = r.loop
    if loop is not None:
        lines.append(
            f"  loop             {_fmt(loop.achieved_rate_hz, '.1f')} Hz achieved (nominal "
            f"{_fmt(loop.nominal_rate_hz, '.0f')} Hz), interval p50 {_fmt(loop.interval_p50_ms, '.3f')} ms "
            f"p99 {_fmt(loop.interval_p99_ms, '.3f')} ms max {_fmt(loop.interval_max_ms, '.3f')} ms"
        )
        lines.append(
            f"  state->command   latency p50 {_fmt(loop.latency_p50_ms, '.3f')} ms "
            f"p90 {_fmt(loop.latency_p90_ms, '.3f')} ms p99 {_fmt(loop.latency_p99_ms, '.3f')} ms "
            f"max {_fmt(loop.latency_max_ms, '.3f')} ms; "
            f"{loop.missing_commands} missing"
            + (f", {loop.late_commands} late (> 1 period)" if loop.late_commands >= 0 else "")
        )
        if math.isfinite(loop.in_time_fraction):
            lines.append(
                f"  in time          {100 * loop.in_time_fraction:.1f} % of the drive's periods applied the answer "
                f"to the previous sample; {loop.skipped_periods} periods skipped"
                + (f"; {loop.degraded_periods} at 0 V (DEGRADED)" if loop.degraded_periods > 0 else "")
            )
            if loop.in_time_fraction < IN_TIME_OK:
                advice = [r for r in REMEDIES if not (loop.process_nodes and "composed" in r)]
                lines.append(f"  remedy           the loop missed deadlines: try {', or '.join(advice)}")
        if loop.cpu_us_per_sample:
            groups = cpu_by_process(loop.cpu_us_per_sample, loop.process_nodes)
            per = ", ".join(f"{label} {us:.0f}" for label, us in groups)
            lines.append(f"  CPU per sample   {per} us (process CPU, median of the diagnostics windows)")
        if loop.diagnostics:
            lines.append(f"  diagnostics      {loop.diagnostics_messages} statuses, worst level {loop.worst_level}")
            for node, keys in sorted(loop.diagnostics.items()):
                shown = _timing_keys(keys) or list(keys)[:6]
                text = ", ".join(f"{k} {keys[k].last:.4g} (max {keys[k].maximum:.4g})" for k in shown)
                lines.append(f"    {node}: {text}")
        elif loop.diagnostics_messages == 0:
            lines.append("  diagnostics      none in this bag")
    for w in r.warnings:
        lines.append(f"  note: {w}")
    return "\n".join(lines)


def comparison_table(reports: Sequence[BagReport]) -> str:
    """One table of several bags with improvement ratios against the ``none`` bag."""
    head = (
        f"{'bag':<28} {'mode':<18} {'timing':<9} {'RMS e [rad]':>11} {'max e [rad]':>11} {'final e':>10} "
        f"{'RMS vs none':>11} {'max vs none':>11} {'dev. model':>10} {'stuck [s]':>9} {'sat [s]':>8} "
        f"{'u_comp RMS':>10} {'du [V]':>8} {'rate [Hz]':>9} {'lat p99':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in reports:
        m = r.metrics
        parts = r.path.rstrip("/").rsplit("/", 2)
        name = "/".join(parts[-2:]) if parts[-1] == "bag" and len(parts) > 1 else parts[-1]
        name = name if len(name) <= 28 else "..." + name[-25:]
        rate = r.loop.achieved_rate_hz if r.loop is not None else math.nan
        lat = r.loop.latency_p99_ms if r.loop is not None else math.nan
        chat = _fmt(m.voltage_chatter_v, ".3f") + ("!" if m.chattering else " ")
        lines.append(
            f"{name:<28} {r.compensation_mode:<18} {r.timing_mode:<9} {_fmt(m.rms_error_rad, '11.3e')} "
            f"{_fmt(m.max_error_rad, '11.3e')} {_fmt(m.final_error_rad, '10.2e')} {_ratio(r.ratio_rms):>11} "
            f"{_ratio(r.ratio_max):>11} {_fmt(m.model_rms_error_rad, '10.2e')} {_fmt(m.stuck_time_s, '9.4f')} "
            f"{_fmt(m.saturated_time_s, '8.4f')} {_fmt(m.compensation_rms_v, '10.3e')} {chat:>8} "
            f"{_fmt(rate, '9.1f'):>9} "
            f"{_fmt(lat, '8.3f'):>8}"
        )
    if not any(r.compensation_mode == "none" for r in reports):
        lines.append("(no bag ran without compensation: no improvement ratios)")
    else:
        lines.append("ratios: error of the `none` bag divided by this bag's (higher is better); lat p99 in ms")
    if any(r.metrics.chattering for r in reports):
        lines.append(f"!: chattering, RMS voltage step du > {CHATTER_LIMIT_V:g} V (not a clean improvement)")
    return "\n".join(lines)


def format_report(reports: Sequence[BagReport]) -> str:
    """Per-bag reports, and the comparison table when there are several bags."""
    parts = [format_bag(r) for r in reports]
    if len(reports) > 1:
        parts.append(comparison_table(reports))
    return "\n\n".join(parts)

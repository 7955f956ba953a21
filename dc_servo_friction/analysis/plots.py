"""PNG figures of recorded runs (matplotlib, Agg canvas, no pyplot state; no rclpy).

The figures a control engineer expects from the paper and from a ROS run:

* ``fig2_position.png``: reference and position with and without compensation (the paper's
  Fig. 2), with a zoomed inset on a velocity reversal;
* ``fig3_velocity.png``: velocity with the band +-v_s/10 (the paper's Fig. 3);
* ``voltage_compensation.png``: u_comp (eq. 10) and the armature voltage u_A;
* ``tracking_error.png``: theta_ref - theta;
* ``friction_velocity.png``: the run's LuGre friction torque F against omega over the static
  Stribeck curve g(v) sgn(v) + alpha2 v (eq. 3), so the pre-sliding hysteresis shows;
* ``loop_timing.png``: histograms of the drive/state receive interval and of the
  state-to-command latency (ROS runs only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dc_servo_friction.analysis.report import BagReport
from dc_servo_friction.bag.run_data import RunData

_DPI = 120
_NONE_COLOR = "tab:red"


def _figure(rows: int = 1, height: float = 4.2) -> tuple[Any, list[Any]]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, height * rows if rows > 1 else height), dpi=_DPI, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)
    return fig, [a for a in axes[:, 0]]


def _ncols(labels: Sequence[str]) -> int:
    """Legend columns that fit a 9-inch figure: fewer for long labels."""
    longest = max((len(x) for x in labels), default=1)
    return max(1, min(len(labels), 4, 110 // (longest + 6)))


def _legend(fig: Any, ax: Any) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if labels:
        fig.legend(handles, labels, loc="outside lower center", ncols=_ncols(labels), fontsize=8)


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path)
    return path


def _label(run: RunData, report: BagReport, many: bool) -> str:
    mode = report.compensation_mode
    if mode == "none":
        text = "without compensation"
    elif mode == "unknown":
        text = run.path.name
    else:
        text = f"with compensation ({mode})"
    return f"{text}, {report.timing_mode}" if many and report.timing_mode != "unknown" else text


def _styles(reports: Sequence[BagReport]) -> list[dict[str, Any]]:
    cycle = ["tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:cyan", "tab:olive"]
    out: list[dict[str, Any]] = []
    k = 0
    for r in reports:
        if r.compensation_mode == "none":
            out.append({"color": _NONE_COLOR, "linestyle": "--"})
        else:
            out.append({"color": cycle[k % len(cycle)], "linestyle": "-"})
            k += 1
    return out


def _reversal_window(t: np.ndarray, vref: np.ndarray) -> tuple[float, float] | None:
    """Time window around the first reversal of the reference velocity (zero crossing with sign change)."""
    ok = np.isfinite(vref)
    if t.size < 10 or not ok.any():
        return None
    s = np.sign(np.where(ok, vref, 0.0))
    nz = np.flatnonzero(s)
    if nz.size < 2:
        return None
    flips = nz[1:][s[nz[1:]] != s[nz[:-1]]]
    if flips.size == 0:
        return None
    k = int(flips[0])
    span = 0.06 * (t[-1] - t[0])
    return float(t[k] - 0.4 * span), float(t[k] + span)


def _mrad(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.asarray(x, float) * 1.0e3
    return out


def plot_position(runs: Sequence[RunData], reports: Sequence[BagReport], path: Path) -> Path:
    """The paper's Fig. 2: reference and position [mrad] against time, and a zoom on a reversal."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 4.6), dpi=_DPI, layout="constrained")
    ax, zoom = fig.subplots(1, 2, width_ratios=(2.4, 1.0))
    many = len(runs) > 1
    first = runs[0]
    t0 = first.signals["t"]
    ref = first.signals.get("reference", t0 * np.nan)
    styles = _styles(reports)
    window = _reversal_window(t0, first.signals.get("reference_velocity", t0 * np.nan))
    zoom_title = "zoom: first reversal"
    if window is None and t0.size > 10:  # no reversal in the run: zoom on the largest tracking error
        err = np.abs(ref - first.signals["theta"])
        if np.isfinite(err).any():
            k = int(np.nanargmax(err))
            span = 0.06 * (t0[-1] - t0[0])
            window = (float(t0[k] - span), float(t0[k] + 0.4 * span))
            zoom_title = "zoom: largest error (no reversal)"
    for axis in (ax, zoom):
        axis.plot(t0, _mrad(ref), color="black", lw=1.2, label="reference θ_ref")
        for run, rep, st in zip(runs, reports, styles, strict=True):
            axis.plot(run.signals["t"], _mrad(run.signals["theta"]), lw=1.0, label=f"θ {_label(run, rep, many)}", **st)
        if not many and "model_theta" in first.signals:
            axis.plot(
                t0, _mrad(first.signals["model_theta"]), color="tab:gray", lw=0.8, ls=":", label="no-load model θ_0"
            )
        axis.set_xlabel("time t [s]")
        axis.grid(True, alpha=0.3)
    ax.set_ylabel("position θ [mrad]")
    ax.set_title("Position tracking (paper Fig. 2)")
    if window is not None:
        lo, hi = window
        sel = (t0 >= lo) & (t0 <= hi)
        r = _mrad(ref[sel])
        if zoom_title.startswith("zoom: largest"):  # show the whole excursion, not just the reference
            parts = [r] + [_mrad(x.signals["theta"][(x.signals["t"] >= lo) & (x.signals["t"] <= hi)]) for x in runs]
            r = np.concatenate(parts)
        r = r[np.isfinite(r)]
        if r.size:
            span = max(float(r.max() - r.min()), 1e-9)
            ylo, yhi = float(r.min()) - 0.6 * span, float(r.max()) + 0.6 * span
            zoom.set_ylim(ylo, yhi)
            ax.indicate_inset((lo, ylo, hi - lo, yhi - ylo), inset_ax=None, edgecolor="0.3")
        zoom.set_xlim(lo, hi)
        zoom.set_title(zoom_title, fontsize=10)
    else:
        zoom.set_visible(False)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=_ncols(labels), fontsize=8)
    return _save(fig, path)


def _vs(run: RunData) -> float:
    cfg = run.config()
    return cfg.friction.vs if cfg is not None else math.nan


def plot_velocity(runs: Sequence[RunData], reports: Sequence[BagReport], path: Path) -> Path:
    """The paper's Fig. 3: velocity [rad/s] with the band +-v_s/10."""
    fig, (ax,) = _figure()
    many = len(runs) > 1
    first = runs[0]
    t0 = first.signals["t"]
    if "reference_velocity" in first.signals:
        ax.plot(t0, first.signals["reference_velocity"], color="black", lw=1.2, label="reference ω_ref")
    for run, rep, st in zip(runs, reports, _styles(reports), strict=True):
        ax.plot(run.signals["t"], run.signals["omega"], lw=0.9, label=f"ω {_label(run, rep, many)}", **st)
    vs = _vs(first)
    if math.isfinite(vs):
        ax.axhspan(-vs / 10, vs / 10, color="tab:orange", alpha=0.12, label=f"±v_s/10 = ±{vs / 10:g} rad/s")
        ax.axhline(vs / 10, color="tab:orange", lw=0.8, ls=":")
        ax.axhline(-vs / 10, color="tab:orange", lw=0.8, ls=":")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("velocity ω [rad/s]")
    ax.set_title("Velocity (paper Fig. 3)")
    ax.grid(True, alpha=0.3)
    _legend(fig, ax)
    return _save(fig, path)


def plot_voltage(runs: Sequence[RunData], reports: Sequence[BagReport], path: Path) -> Path:
    """u_comp (eq. 10) and the armature voltage u_A [V] against time."""
    fig, (ax1, ax2) = _figure(2, 3.0)
    many = len(runs) > 1
    for run, rep, st in zip(runs, reports, _styles(reports), strict=True):
        t = run.signals["t"]
        label = _label(run, rep, many)
        if "u_comp" in run.signals:
            ax1.plot(t, run.signals["u_comp"], lw=0.9, label=label, **st)
        if "voltage" in run.signals:
            ax2.plot(t, run.signals["voltage"], lw=0.9, label=label, **st)
    ax1.set_ylabel("u_comp [V]")
    ax1.set_title("Friction compensation u_comp = û_A − u_A0 (eq. 10) and armature voltage")
    ax2.set_ylabel("u_A [V]")
    ax2.set_xlabel("time t [s]")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    _legend(fig, ax1)
    return _save(fig, path)


def plot_error(runs: Sequence[RunData], reports: Sequence[BagReport], path: Path) -> Path:
    """Tracking error theta_ref - theta [mrad] against time."""
    fig, (ax,) = _figure()
    many = len(runs) > 1
    for run, rep, st in zip(runs, reports, _styles(reports), strict=True):
        err = run.signals["reference"] - run.signals["theta"]
        ax.plot(
            run.signals["t"],
            _mrad(err),
            lw=0.9,
            label=f"{_label(run, rep, many)}: RMS {rep.metrics.rms_error_rad * 1e3:.3g} mrad",
            **st,
        )
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("tracking error θ_ref − θ [mrad]")
    ax.set_title("Tracking error")
    ax.grid(True, alpha=0.3)
    _legend(fig, ax)
    return _save(fig, path)


def plot_friction(runs: Sequence[RunData], reports: Sequence[BagReport], path: Path) -> Path | None:
    """Friction torque F [N*m] against omega [rad/s] over the Stribeck curve of eq. 3."""
    from dc_servo_friction.core.lugre import steady_state_friction

    have = [(run, rep) for run, rep in zip(runs, reports, strict=True) if "friction_torque" in run.signals]
    if not have:
        return None
    fig, (ax,) = _figure(height=5.0)
    many = len(have) > 1
    vmax = 0.0
    for (run, rep), st in zip(have, _styles([r for _, r in have]), strict=True):
        w = run.signals["omega"]
        f = run.signals["friction_torque"]
        ok = np.isfinite(w) & np.isfinite(f)
        if ok.any():
            vmax = max(vmax, float(np.max(np.abs(w[ok]))))
        ax.plot(w[ok], f[ok], lw=0.6, marker=".", ms=1.5, alpha=0.7, label=f"run: {_label(run, rep, many)}", **st)
    cfg = have[0][0].config()
    if cfg is not None:
        v_hi = max(vmax * 1.15, 1e-6)
        v = np.linspace(-v_hi, v_hi, 801)
        g = np.array([steady_state_friction(float(x), cfg.friction) for x in v])
        ax.plot(v, g, color="black", lw=1.4, label="steady state g(v) sgn(v) + α2 v (eq. 3)")
        fr = cfg.friction
        ax.axhline(fr.Fs, color="0.5", lw=0.6, ls=":")
        ax.axhline(-fr.Fs, color="0.5", lw=0.6, ls=":", label=f"±F_S = ±{fr.Fs:g} N·m")
        ax.axhline(fr.Fc, color="0.7", lw=0.6, ls="--")
        ax.axhline(-fr.Fc, color="0.7", lw=0.6, ls="--", label=f"±F_C = ±{fr.Fc:g} N·m")
        ax.set_xlim(-v_hi, v_hi)
    ax.axvline(0.0, color="black", lw=0.5)
    ax.set_xlabel("velocity ω [rad/s]")
    ax.set_ylabel("friction torque F [N·m]")
    ax.set_title("LuGre friction against velocity: Stribeck curve and pre-sliding hysteresis")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def _diagnostic_latencies(reports: Sequence[BagReport]) -> dict[str, dict[str, float]]:
    """``node: name -> {p50, p99, max}`` [ms] from diagnostics keys ``<name>_<q>_us`` (max over the run)."""
    out: dict[str, dict[str, float]] = {}
    for rep in reports:
        if rep.loop is None:
            continue
        for node, keys in rep.loop.diagnostics.items():
            for key, stats in keys.items():
                for q in ("p50", "p99", "max"):
                    suffix = f"_{q}_us"
                    if key.endswith(suffix):
                        name = f"{node.rsplit('/', 1)[-1]}: {key[: -len(suffix)]}"
                        out.setdefault(name, {})[q] = stats.maximum * 1e-3
    return out


def plot_loop_timing(runs: Sequence[RunData], reports: Sequence[BagReport], path: Path) -> Path | None:
    """Histograms [ms] of the drive/state receive interval and state-to-command latency; diagnostics latencies."""
    from matplotlib.figure import Figure

    data = []
    for run, rep in zip(runs, reports, strict=True):
        if rep.loop is None:
            continue
        state = run.receive_ns.get("drive/state")
        command = run.receive_ns.get("drive/command")
        if state is None:
            continue
        rs = state[state >= 0]
        interval = np.diff(rs) * 1e-6 if rs.size > 1 else np.empty(0)
        latency = np.empty(0)
        if command is not None:
            both = (state >= 0) & (command >= 0)
            latency = (command[both] - state[both]) * 1e-6
        data.append((run, rep, interval[interval > 0], latency[latency > 0]))
    diag = _diagnostic_latencies(reports)
    if not any(d[2].size or d[3].size for d in data) and not diag:
        return None
    rows = 3 if diag else 2
    fig = Figure(figsize=(9.0, 3.2 * rows), dpi=_DPI, layout="constrained")
    axes = fig.subplots(rows, 1)
    ax1, ax2 = axes[0], axes[1]
    many = len(data) > 1
    values = np.concatenate([np.concatenate([d[2], d[3]]) for d in data]) if data else np.empty(0)
    lo = max(float(values.min()) if values.size else 1e-3, 1e-3)
    hi = max(float(values.max()) if values.size else 1.0, lo * 10)
    bins = np.logspace(np.log10(lo * 0.9), np.log10(hi * 1.1), 70)
    for (run, rep, interval, latency), st in zip(data, _styles([d[1] for d in data]), strict=True):
        label = _label(run, rep, many)
        if interval.size:
            ax1.hist(interval, bins=bins, histtype="step", color=st["color"], label=f"{label} (n = {interval.size})")
        if latency.size:
            ax2.hist(latency, bins=bins, histtype="step", color=st["color"], label=f"{label} (n = {latency.size})")
    rate = next((d[1].loop.nominal_rate_hz for d in data if d[1].loop is not None), math.nan)
    for ax, what in ((ax1, "nominal period"), (ax2, "one period")):
        if math.isfinite(rate) and rate > 0:
            ax.axvline(1e3 / rate, color="black", lw=0.8, ls="--", label=f"{what} {1e3 / rate:g} ms")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylabel("samples")
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(fontsize=8)
    ax1.set_xlabel("drive/state receive interval at the recorder [ms]")
    ax2.set_xlabel("state → command latency at the recorder [ms]")
    ax1.set_title(f"Loop timing ({reports[0].timing_mode})")
    if diag:
        ax3 = axes[2]
        names = sorted(diag)
        y = np.arange(len(names))
        for j, (q, color) in enumerate((("p50", "tab:blue"), ("p99", "tab:orange"), ("max", "tab:red"))):
            vals = [diag[n].get(q, math.nan) for n in names]
            ax3.barh(y + (j - 1) * 0.27, vals, height=0.25, color=color, label=q)
        ax3.set_yticks(y, names, fontsize=8)
        ax3.set_xscale("log")
        ax3.set_xlabel("latency reported in diagnostics (worst window of the run) [ms]")
        ax3.grid(True, alpha=0.3, which="both", axis="x")
        ax3.legend(fontsize=8)
    return _save(fig, path)


def write_plots(runs: Sequence[RunData], reports: Sequence[BagReport], directory: Path) -> list[Path]:
    """Write every figure that the bags have data for into ``directory``; return the files."""
    directory.mkdir(parents=True, exist_ok=True)
    files = [
        plot_position(runs, reports, directory / "fig2_position.png"),
        plot_velocity(runs, reports, directory / "fig3_velocity.png"),
        plot_voltage(runs, reports, directory / "voltage_compensation.png"),
        plot_error(runs, reports, directory / "tracking_error.png"),
        plot_friction(runs, reports, directory / "friction_velocity.png"),
        plot_loop_timing(runs, reports, directory / "loop_timing.png"),
    ]
    return [f for f in files if f is not None]

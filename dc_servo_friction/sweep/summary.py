"""The JSON summary of a sweep table: per mode, the spread of the tracking error and its ratio against ``none``.

The ratio is the one `dc-servo simulate` prints: RMS error of ``none`` / RMS error of the mode, at the
same point (higher is better).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from dc_servo_friction.analysis.metrics import ratio_vs_none
from dc_servo_friction.sweep.driver import SweepRun
from dc_servo_friction.sweep.spec import SweepSpec

if TYPE_CHECKING:
    import pandas as pd

#: The metric the summary and the plots rank the modes by.
METRIC = "rms_error_rad"


def _stats(values: Any) -> dict[str, float | int]:
    clean = values[values.notna()]
    if clean.size == 0:
        return {"count": 0}
    return {
        "count": int(clean.size),
        "min": float(clean.min()),
        "median": float(clean.median()),
        "max": float(clean.max()),
        "mean": float(clean.mean()),
    }


def with_ratio_vs_none(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows of the modes other than ``none`` with a column ``ratio_vs_none`` (empty without ``none`` runs).

    The ratio is :func:`~dc_servo_friction.analysis.metrics.ratio_vs_none` of the same point's ``none`` run.
    """
    none = frame[frame["mode"] == "none"].set_index("point")[METRIC]
    others = frame[frame["mode"] != "none"].copy()
    pairs = zip(others["point"].map(none), others[METRIC], strict=True)
    others["ratio_vs_none"] = [ratio_vs_none(float(n), float(e)) for n, e in pairs]
    return others[others["ratio_vs_none"].notna()]


def summarize(frame: pd.DataFrame, spec: SweepSpec, run: SweepRun) -> dict[str, Any]:
    """The summary object of `dc-servo sweep --json`."""
    modes: dict[str, Any] = {}
    ratios = with_ratio_vs_none(frame) if "none" in set(frame["mode"]) else None
    for mode in spec.modes:
        rows = frame[frame["mode"] == mode]
        entry: dict[str, Any] = {
            "runs": len(rows),
            "diverged": int(rows["diverged"].astype(bool).sum()) if "diverged" in rows else 0,
            METRIC: _stats(rows[METRIC]),
        }
        if ratios is not None and mode != "none":
            entry["ratio_vs_none"] = _stats(ratios[ratios["mode"] == mode]["ratio_vs_none"])
        modes[mode] = entry
    return {
        "table": str(run.table),
        "backend": run.backend,
        "runs": run.total,
        "skipped": run.skipped,
        "ran": run.ran,
        "rows": len(frame),
        "wall_time_s": run.wall_time_s,
        "runs_per_min": None if math.isnan(run.runs_per_min) else run.runs_per_min,
        "grids": {g.key: list(g.values) for g in spec.grids},
        "samples": {s.key: {"distribution": s.distribution, "a": s.a, "b": s.b} for s in spec.samples},
        "n": spec.n,
        "seed": spec.seed,
        "modes": modes,
    }

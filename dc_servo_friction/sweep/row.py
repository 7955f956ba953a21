"""The metrics of one run as one flat row: the JSON object of `dc-servo simulate --json` and a sweep table row."""

from __future__ import annotations

import math

from dc_servo_friction.analysis.metrics import compute
from dc_servo_friction.core.engine import RunResult
from dc_servo_friction.core.loop import LoopCheck

#: Columns that depend on the machine and the moment, not on the run (left out when runs are compared).
TIMING_COLUMNS: tuple[str, ...] = ("wall_time_s", "realtime_factor", "jit_startup_s", "jit_cache_hit")


def loop_columns(loop: LoopCheck | None) -> dict[str, object]:
    """The whole-loop check as flat columns: verdict, worst-case margins over the family, the true plant's margins.

    The true plant is the drive itself: its own case where the controller's nominal model differs
    from it, else the nominal case. All NaN (verdict None) without a check.
    """
    if loop is None:
        return dict.fromkeys(LOOP_COLUMNS, math.nan) | {"loop_ok": None}
    d = loop.as_dict()
    true = loop.case("true") or loop.cases[0]
    return {
        "loop_ok": loop.ok,
        "loop_worst_gain_margin_db": d["worst_gain_margin_db"],
        "loop_worst_gain_margin_case": d["worst_gain_margin_case"],
        "loop_worst_phase_margin_deg": d["worst_phase_margin_deg"],
        "loop_worst_phase_margin_case": d["worst_phase_margin_case"],
        "loop_max_pole_radius": d["max_pole_radius"],
        "true_plant_gain_margin_db": true.gain_margin_db,
        "true_plant_phase_margin_deg": true.phase_margin_deg,
        "true_plant_pole_radius": true.max_pole_radius,
    }


#: The columns of :func:`loop_columns`.
LOOP_COLUMNS: tuple[str, ...] = (
    "loop_ok",
    "loop_worst_gain_margin_db",
    "loop_worst_gain_margin_case",
    "loop_worst_phase_margin_deg",
    "loop_worst_phase_margin_case",
    "loop_max_pole_radius",
    "true_plant_gain_margin_db",
    "true_plant_phase_margin_deg",
    "true_plant_pole_radius",
)


def result_row(result: RunResult, reference_label: str) -> dict[str, object]:
    """The metrics of one run as the JSON object of `--json`."""
    cfg = result.config
    m = compute(result.signals, cfg.analysis.stuck_velocity)
    row: dict[str, object] = {
        "mode": cfg.compensation.mode,
        "reference": reference_label,
        "amplitude_rad": cfg.reference.amplitude,
        "kp_v_per_rad": result.gain.kp,
        "kp_requested_v_per_rad": result.gain.requested,
        "kp_clamped": result.gain.clamped,
        "tau_q_s": result.gain.tau_q,
        "guard_note": result.gain.guard_note,
        **loop_columns(result.gain.loop),
    }
    row.update(m.as_dict())
    row.update(
        sim_time_s=result.sim_time_s,
        wall_time_s=result.wall_time_s,
        realtime_factor=result.realtime_factor,
        engine_backend=result.meta.get("backend"),
        # This process's one-off cost of the compiled loop: a compile, or a load from numba's disk cache.
        jit_startup_s=result.meta.get("jit_startup_s"),
        jit_cache_hit=result.meta.get("jit_cache_hit"),
    )
    return row

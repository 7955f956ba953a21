"""The metrics of one run as one flat row: the JSON object of `dc-servo simulate --json` and a sweep table row."""

from __future__ import annotations

from dc_servo_friction.analysis.metrics import compute
from dc_servo_friction.core.engine import RunResult

#: Columns that depend on the machine and the moment, not on the run (left out when runs are compared).
TIMING_COLUMNS: tuple[str, ...] = ("wall_time_s", "realtime_factor", "jit_startup_s", "jit_cache_hit")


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
        "loop_check": result.gain.loop.as_dict() if result.gain.loop is not None else None,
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

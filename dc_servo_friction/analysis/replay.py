"""Replay: recompute the controller's commands from a bag's recorded measurements (no rclpy).

Feeds the recorded ``reference``, ``drive/state`` and (for ``model_following``) ``model/state``
samples through :class:`~dc_servo_friction.core.controller.PositionController`, configured from the
bag's custom_data with the gain of :func:`~dc_servo_friction.core.engine.gain_for`, and compares
each recomputed u_A with the ``drive/command`` recorded for the same stamp. Matching commands
prove the record complete and the controller deterministic: an offline-engine or lock-step bag
replays to 0 V (tolerance 1e-9 V).

Hold semantics for real-time bags: the controller is stepped once per ``drive/state`` stamp that
has a recorded command (a stamp without one was not answered, so the controller did not step on
it); a reference or model sample missing for a stamp is held from the last one received, as the
controller node holds its latest input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.run_data import RunData

#: Default tolerance on |recomputed - recorded| [V].
DEFAULT_TOLERANCE_V = 1.0e-9


@dataclass(frozen=True)
class ReplayResult:
    """Outcome of a replay.

    Attributes:
        mode: Compensation mode replayed.
        kp_v_per_rad: P gain used [V/rad].
        compared: Number of commands compared.
        skipped: drive/state samples without a recorded command (controller not stepped).
        held: Samples where the reference or model input was held from an earlier stamp.
        max_abs_diff_v: max |u_recomputed - u_recorded| [V].
        first_diff_index: Index (into the bag's drive/state samples) of the first command that differs
            by more than the tolerance, or None.
        first_diff_t_s: Its time [s] (NaN if none).
        first_diff_recorded_v: Recorded command there [V] (NaN if none).
        first_diff_recomputed_v: Recomputed command there [V] (NaN if none).
        tolerance_v: Tolerance used [V].
        notes: One-line remarks (gain mismatch, ...).
    """

    mode: str
    kp_v_per_rad: float
    compared: int
    skipped: int
    held: int
    max_abs_diff_v: float
    first_diff_index: int | None
    first_diff_t_s: float
    first_diff_recorded_v: float
    first_diff_recomputed_v: float
    tolerance_v: float
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True if every compared command is within the tolerance."""
        return self.compared > 0 and self.first_diff_index is None


def replay(run: RunData, tolerance_v: float = DEFAULT_TOLERANCE_V) -> ReplayResult:
    """Recompute the commands of a bag and compare them with the recorded ones.

    Args:
        run: Bag read by :func:`~dc_servo_friction.bag.align.read_bag`.
        tolerance_v: Largest accepted |Δu| [V].

    Raises:
        BagError: The bag has no configuration, no reference or no recorded commands.
    """
    from dc_servo_friction.core.controller import PositionController
    from dc_servo_friction.core.engine import gain_for

    cfg = run.config()
    if cfg is None:
        msg = f"{run.path}: bag has no 'config' in its custom_data; cannot configure the controller"
        raise BagError(msg)
    for topic in ("reference", "drive/command"):
        if not run.has(topic):
            msg = f"{run.path}: bag has no {topic} messages; nothing to replay"
            raise BagError(msg)
    notes: list[str] = []
    decision = gain_for(cfg)
    kp = decision.kp
    recorded = run.custom_json("gain")
    if isinstance(recorded, dict) and "kp" in recorded:
        rec_kp = float(recorded["kp"])
        if not math.isclose(rec_kp, kp, rel_tol=1e-12, abs_tol=0.0):
            notes.append(f"recorded Kp {rec_kp!r} V/rad differs from the recomputed {kp!r} V/rad (recomputed used)")
    ctrl = PositionController.guarded(cfg, decision)
    uses_model = ctrl.mode == "model_following"
    sig = run.signals
    n = run.stamp_ns.size
    nan = np.full(n, math.nan)
    ref = sig.get("reference", nan).tolist()
    theta = sig["theta"].tolist()
    omega = sig["omega"].tolist()
    current = sig["current"].tolist()
    m_omega = sig.get("model_omega", nan).tolist()
    m_current = sig.get("model_current", nan).tolist()
    u_rec = sig.get("voltage", nan).tolist()
    t = sig["t"].tolist()
    last_ref = math.nan
    last_mw: float | None = None
    last_mi: float | None = None
    compared = skipped = held = 0
    max_diff = 0.0
    first: int | None = None
    first_rec = first_new = math.nan
    for k in range(n):
        u_k = u_rec[k]
        r_k = ref[k]
        was_held = False
        if math.isfinite(r_k):
            last_ref = r_k
        else:
            was_held = True
        mw, mi = m_omega[k], m_current[k]
        if math.isfinite(mw) and math.isfinite(mi):
            last_mw, last_mi = mw, mi
        elif uses_model:
            was_held = True
        if not math.isfinite(u_k):
            skipped += 1
            continue
        if not math.isfinite(last_ref):
            skipped += 1
            continue
        held += 1 if was_held else 0
        if uses_model:
            out = ctrl.step(last_ref, theta[k], omega[k], current[k], last_mw, last_mi)
        else:
            out = ctrl.step(last_ref, theta[k], omega[k], current[k])
        diff = abs(out.voltage - u_k)
        compared += 1
        if not math.isfinite(diff):
            diff = math.inf
        max_diff = max(max_diff, diff)
        if first is None and diff > tolerance_v:
            first, first_rec, first_new = k, u_k, out.voltage
    return ReplayResult(
        mode=ctrl.mode,
        kp_v_per_rad=kp,
        compared=compared,
        skipped=skipped,
        held=held,
        max_abs_diff_v=max_diff if compared else math.nan,
        first_diff_index=first,
        first_diff_t_s=t[first] if first is not None else math.nan,
        first_diff_recorded_v=first_rec,
        first_diff_recomputed_v=first_new,
        tolerance_v=tolerance_v,
        notes=notes,
    )


def format_replay(run: RunData, result: ReplayResult) -> str:
    """Text summary of a replay."""
    r = result
    lines = [
        f"{run.path}: replayed {r.compared} commands (mode {r.mode}, Kp {r.kp_v_per_rad:.6g} V/rad, "
        f"timing {run.timing_mode}); {r.skipped} samples without a command, {r.held} with held inputs",
        f"max |Δu| = {r.max_abs_diff_v:.3e} V (tolerance {r.tolerance_v:.1e} V)",
    ]
    if r.first_diff_index is not None:
        lines.append(
            f"first difference at sample {r.first_diff_index} (t = {r.first_diff_t_s:.6f} s): recorded "
            f"{r.first_diff_recorded_v!r} V, recomputed {r.first_diff_recomputed_v!r} V"
        )
    else:
        lines.append("every recomputed command matches the recorded one" if r.compared else "nothing compared")
    lines.extend(f"note: {n}" for n in r.notes)
    return "\n".join(lines)

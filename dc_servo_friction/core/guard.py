"""The whole-loop guard: a scheduled gain checked by :func:`.loop.check_loop`, then kept, clamped or refused.

``control.stability_policy = refuse`` raises when the whole loop (:mod:`.loop`) misses its margins.
``clamp`` never raises; it takes the first of, in this order:

1. the scheduled Kp and the configured tau_q, if the whole check passes;
2. the configured or a slower Q filter (:data:`TAU_STEPS`), the first at which some Kp passes the whole
   check, at the largest such Kp <= the scheduled one (down to :data:`KP_FLOOR` times the largest Kp
   that meets the nominal margins there: a family corner may need a lower gain than the nominal model);
3. the first such candidate that is stable on the nominal and the true plant, noted NOT ROBUST;
4. the configured tau_q with a lower compensation gain (:data:`GAIN_STEPS`), passing the whole check or,
   failing that, stable on the nominal and true plant (NOT ROBUST);
5. no compensation (gain 0; a mode without observer: as scheduled) at the scheduled Kp, noted NOT STABLE
   when that loop is unstable on the nominal or true plant.

Every change is stated in ``GainDecision.guard_note``; the decision carries the Kp, tau_q and compensation
gain the controller then runs with (:meth:`~dc_servo_friction.core.controller.PositionController.guarded`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from functools import lru_cache

from dc_servo_friction.core.loop import LoopCheck, check_loop, loop_key, nominal_ok, passes
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schedule import GainDecision
from dc_servo_friction.core.schema import ConfigError

#: Slower Q filters the guard tries, as factors of the configured tau_q.
TAU_STEPS = tuple(1.2**j for j in range(16))
#: The lowest Kp the search tries at one tau_q, as a factor of the largest Kp meeting the nominal margins.
KP_FLOOR = 0.5
#: Lower compensation gains the guard's last resort tries, as factors of ``compensation.gain``.
GAIN_STEPS = (0.5, 0.25, 0.125, 0.0)

#: A candidate: (Kp [V/rad], tau_q [s], its whole-loop check).
_Candidate = tuple[float, float, LoopCheck]


def observer_tau(config: Config) -> float:
    """The Q filter time constant [s] the configured mode uses (NaN for a mode without observer)."""
    comp = config.compensation
    if comp.mode == "inverse_model":
        return comp.tau_q
    if comp.mode == "model_following":
        return comp.tau_q_model_following
    return math.nan


def _largest(ok: Callable[[float], bool], kp_max: float, floor: float, steps: int) -> float:
    """Largest Kp in [floor kp_max, kp_max] [V/rad] with ok(Kp), bisected in log Kp (0 if ok(floor kp_max) fails)."""
    if ok(kp_max):
        return kp_max
    lo, hi = floor * kp_max, kp_max
    if not ok(lo):
        return 0.0
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _largest_gain(config: Config, kp_max: float, tau_q: float) -> float:
    """Largest Kp <= kp_max [V/rad] at which the nominal free loop meets the margins (0 if none >= kp_max / 100)."""
    return _largest(lambda kp: nominal_ok(config, kp, tau_q), kp_max, 0.01, 14)


def _largest_passing(config: Config, kp_max: float, tau_q: float) -> float:
    """Largest Kp in [KP_FLOOR kp_max, kp_max] [V/rad] that passes the whole check (0 if none)."""
    return _largest(lambda kp: passes(config, kp, tau_q), kp_max, KP_FLOOR, 8)


def _plants_stable(chk: LoopCheck) -> bool:
    return all(c.stable for c in chk.cases if c.plant in ("nominal", "true"))


def _search(config: Config, kp_max: float, taus: tuple[float, ...]) -> tuple[_Candidate | None, _Candidate | None]:
    """(first candidate passing the whole check, first stable on the nominal and true plant) over ``taus``."""
    fallback: _Candidate | None = None
    for tau in taus:
        kp_nominal = _largest_gain(config, kp_max, tau)
        if kp_nominal <= 0.0:
            continue
        kp = _largest_passing(config, kp_nominal, tau)
        if kp > 0.0:
            return (kp, tau, check_loop(config, kp, tau)), fallback
        if fallback is None:
            chk = check_loop(config, kp_nominal, tau)
            if _plants_stable(chk):
                fallback = (kp_nominal, tau, chk)
    return None, fallback


def _at(kp: float, tau: float) -> str:
    return f"Kp = {kp:.4g} V/rad" + (f", tau_q = {tau * 1e3:.3g} ms" if math.isfinite(tau) else "")


def guard(config: Config, decision: GainDecision) -> GainDecision:
    """Apply the whole-loop check to a scheduled gain by ``control.stability_policy`` (module docstring).

    Raises:
        ConfigError: the policy is ``refuse`` and the loop fails.
    """
    kp, tau, chk, note, comp_gain = _choice(loop_key(config), decision.kp)
    clamped = decision.clamped or kp < decision.kp
    return replace(decision, kp=kp, clamped=clamped, tau_q=tau, loop=chk, guard_note=note, comp_gain=comp_gain)


#: What the guard chose: (Kp [V/rad], tau_q [s], its whole-loop check, the note, the compensation gain).
_Choice = tuple[float, float, LoopCheck, str, float]


# Keyed on the loop and the gain the schedule gives, not on the gain choice that gave it: a live set of
# control.Kp_xd whose gain stays clamped to the same margin limit costs no search.
@lru_cache(maxsize=1024)
def _choice(config: Config, kp_scheduled: float) -> _Choice:
    tau0 = observer_tau(config)
    first = check_loop(config, kp_scheduled, tau0)
    if first.ok:
        return kp_scheduled, tau0, first, "", math.nan
    mode = config.compensation.mode
    if config.control.stability_policy == "refuse":
        msg = (
            f"{mode} at {_at(kp_scheduled, tau0)} fails the whole-loop check: "
            f"{first.reason} (control.stability_policy = refuse)"
        )
        raise ConfigError(msg)

    def chosen(cand: _Candidate, note: str, comp_gain: float = math.nan) -> _Choice:
        kp, tau, chk = cand
        return kp, tau, chk, note, comp_gain

    taus = tuple(tau0 * f for f in TAU_STEPS) if math.isfinite(tau0) else (tau0,)
    found, fallback = _search(config, kp_scheduled, taus)
    if found is not None:
        return chosen(found, f"whole-loop guard: {first.reason}; clamped to {_at(found[0], found[1])}")
    if fallback is not None:
        return chosen(
            fallback,
            f"whole-loop guard: NOT ROBUST, no slower Q filter and lower Kp pass the whole check; running at "
            f"{_at(fallback[0], fallback[1])}, stable on the nominal and true plant only: {fallback[2].reason}",
        )
    # Last resort: the compensation itself destabilises the loop at every filter and gain tried.
    g0 = config.compensation.gain
    for factor in GAIN_STEPS if math.isfinite(tau0) else ():
        lowered = replace(config, compensation=replace(config.compensation, gain=g0 * factor))
        found, fallback = _search(lowered, kp_scheduled, (tau0,))
        cand = found or fallback
        if cand is not None:
            robust = "" if found is not None else "NOT ROBUST (stable on the nominal and true plant only), "
            note = (
                f"whole-loop guard: {robust}no slower Q filter and lower Kp are stable at compensation.gain = "
                f"{g0:g}; compensation gain lowered to {g0 * factor:g} at {_at(cand[0], cand[1])}: {first.reason}"
            )
            return chosen(cand, note, comp_gain=g0 * factor)
    observer = math.isfinite(tau0)
    off = replace(config, compensation=replace(config.compensation, gain=0.0)) if observer else config
    chk = check_loop(off, kp_scheduled, tau0)
    verdict = "" if _plants_stable(chk) else "NOT STABLE, "
    how = "without compensation (gain 0)" if observer else "as scheduled"
    note = (
        f"whole-loop guard: {verdict}no Q filter, Kp or compensation gain tried passes; running {how} at "
        f"{_at(kp_scheduled, tau0)}: {chk.reason or first.reason}"
    )
    return chosen((kp_scheduled, tau0, chk), note, comp_gain=0.0 if observer else math.nan)

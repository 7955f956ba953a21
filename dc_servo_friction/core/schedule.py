"""Controller transfer functions, stability margins of the no-load loop and gain scheduling (eqs. 5-8, 11).

Controller (between the P gain and the motor voltage):

    H_R(s)     = 1 / (1 + s T_F)                                               (6)
    H_inv(s)   = (wc/wN)^2 (s^2 + 2 xi wN s + wN^2) / (s^2 + 2 xi wc s + wc^2)   (7, normalised)

As printed, eq. 7 has DC gain (wN/wc)^2; the factor (wc/wN)^2 makes it unity so Kp keeps the
meaning of eq. 11 (volts per radian of position error). xi is the damping ratio of the drive's own
denominator T_m T_A s^2 + T_m s + 1 (eq. 5), so H_inv * H_Mcc = wc^2 / (K_phi (s^2 + 2 xi wc s + wc^2)):
the motor poles are replaced by the wc poles.

The no-load loop used for the margins is the discrete loop as it runs: Kp * C(z) * P(z) * z^-1 with
C = Tustin(H_R H_inv), P = ZOH(H_Mcc(s) / s) and one period of computation delay (the command
computed from sample k is applied from sample k+1 on).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dc_servo_friction.core.params import ControlParams, DriveParams
from dc_servo_friction.core.schema import ConfigError

if TYPE_CHECKING:
    from dc_servo_friction.core.loop import LoopCheck


def controller_tf(drive: DriveParams, control: ControlParams) -> tuple[list[float], list[float]]:
    """Return (num, den) in s of H_R(s) * H_inv(s) (eqs. 6-7, unity DC gain)."""
    wn, xi = drive.wN, drive.xi
    wc = control.wc_ratio * wn
    k = (wc / wn) ** 2
    num = np.polymul([k], [1.0, 2.0 * xi * wn, wn * wn])
    den = np.polymul([control.T_F, 1.0], [1.0, 2.0 * xi * wc, wc * wc])
    return [float(x) for x in num], [float(x) for x in den]


def motor_tf(drive: DriveParams) -> tuple[list[float], list[float]]:
    """Return (num, den) of omega/u_A = H_Mcc(s) = 1 / (K_phi (T_m T_A s^2 + T_m s + 1)) (eq. 5)."""
    return [1.0], [drive.K_phi * drive.Tm * drive.Ta, drive.K_phi * drive.Tm, drive.K_phi]


def open_loop(drive: DriveParams, control: ControlParams) -> tuple[np.ndarray, np.ndarray]:
    """Return (num, den) in z of the unit-gain discrete loop C(z) P(z) z^-1."""
    dt = control.dt_s
    cn, cd = controller_tf(drive, control)
    from scipy import signal  # not at import (core.filters)

    cbd, cad, _ = signal.cont2discrete((cn, cd), dt, method="bilinear")
    mn, md = motor_tf(drive)
    pbd, pad, _ = signal.cont2discrete((mn, np.polymul(md, [1.0, 0.0])), dt, method="zoh")
    num = np.polymul(np.squeeze(cbd), np.squeeze(pbd))
    den = np.polymul(np.polymul(np.squeeze(cad), np.squeeze(pad)), [1.0, 0.0])
    return np.trim_zeros(np.atleast_1d(num), "f"), np.atleast_1d(den)


@dataclass(frozen=True)
class Margins:
    """Stability of the no-load loop at one gain.

    Attributes:
        kp: P gain [V/rad].
        gain_margin_db: Gain margin [dB] (inf if the phase never crosses -180 deg).
        phase_margin_deg: Phase margin [deg].
        crossover_rad_s: Gain crossover frequency [rad/s].
        max_pole_radius: Largest closed-loop pole magnitude (< 1: stable).
    """

    kp: float
    gain_margin_db: float
    phase_margin_deg: float
    crossover_rad_s: float
    max_pole_radius: float

    @property
    def stable(self) -> bool:
        """True if every closed-loop pole lies inside the unit circle."""
        return self.max_pole_radius < 1.0


@functools.lru_cache(maxsize=32)
def frequency_grid(dt_s: float, *, coarse: bool = False) -> np.ndarray:
    """Frequencies [rad/s] from 1e-3 rad/s to Nyquist for the margin search (``coarse``: a quarter of them).

    Cached per rate, and read-only: every loop of one rate shares it.
    """
    nyquist = math.pi / dt_s
    n_log, n_lin = (1000, 501) if coarse else (4000, 2001)
    # Log spacing for the crossover, plus a fine linear band up to and including Nyquist, where folded
    # poles can make the phase cross -180 deg again.
    grid = np.unique(
        np.concatenate([np.logspace(-3.0, math.log10(nyquist), n_log), np.linspace(0.9 * nyquist, nyquist, n_lin)])
    )
    grid.flags.writeable = False
    return grid


def horner(coefficients: list[float], z: complex) -> complex:
    """The polynomial (highest power first) at one complex z, by Horner's rule in the order np.polyval uses."""
    acc = 0j
    for c in coefficients:
        acc = acc * z + c
    return acc


def negative_real_crossings(at: Callable[[float], complex], w: np.ndarray, resp: np.ndarray) -> tuple[float, ...]:
    """Real parts (< 0) of a loop response where it crosses the negative real axis.

    ``resp`` is the response on the grid ``w`` [rad/s], ``at`` the exact response at one frequency;
    each sign change of the imaginary part on the grid is refined on ``at`` (Brent's method to a
    relative 1e-13 in frequency), so the margins do not depend on the grid.
    """
    from scipy import optimize  # not at import (core.filters)

    crossings = []
    im_, re_ = resp.imag, resp.real
    for j in np.nonzero(np.diff(np.sign(im_)) != 0)[0]:
        if re_[j] >= 0.0 and re_[j + 1] >= 0.0:
            continue  # a crossing of the positive real axis sets no gain margin
        lo, hi = float(w[j]), float(w[j + 1])
        if im_[j] == 0.0 or im_[j + 1] == 0.0:
            w_x = lo if im_[j] == 0.0 else hi
        else:  # refine the crossing on the exact response, not the grid
            im_lo, im_hi = at(lo).imag, at(hi).imag
            if (im_lo > 0.0) == (im_hi > 0.0):
                # The exact form disagrees with the grid's sign at an end: there the imaginary part is at
                # the rounding level, so that end is the crossing to rounding.
                w_x = lo if abs(im_lo) <= abs(im_hi) else hi
            else:
                w_x = float(
                    optimize.brentq(lambda f: at(f).imag, lo, hi, xtol=1e-13 * hi, rtol=4.0 * np.finfo(float).eps)
                )
        re_x = at(w_x).real
        if re_x < 0.0:
            crossings.append(re_x)
    return tuple(crossings)


def phase_margin(mag: np.ndarray, phase: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """(phase margin [deg], crossover [rad/s]): the smallest over every crossing of |L| = 1 on the grid w.

    ``mag`` and ``phase`` [rad] are the loop's magnitude and unwrapped phase on w; inf and 0 without
    a gain crossover.
    """
    pm_deg, wc = math.inf, 0.0
    for j in np.nonzero(np.diff(np.sign(mag - 1.0)))[0]:
        frac = math.log(1.0 / mag[j]) / math.log(mag[j + 1] / mag[j])
        ph = phase[j] + frac * (phase[j + 1] - phase[j])
        pm = math.degrees(ph + math.pi)
        pm = (pm + 180.0) % 360.0 - 180.0  # distance of the crossover phase from -180 deg
        if pm < pm_deg:
            pm_deg, wc = pm, float(w[j] * (w[j + 1] / w[j]) ** frac)
    return pm_deg, wc


def response_margins(
    gain: Callable[[np.ndarray], np.ndarray], w: np.ndarray, at: Callable[[float], complex] | None = None
) -> tuple[float, float, float]:
    """Return (gain margin [dB], phase margin [deg], crossover [rad/s]) of a negative-feedback loop gain.

    ``gain`` maps frequencies [rad/s] to the complex loop gain; w is the search grid; ``at``, if given,
    is the same gain at one frequency (a faster scalar form for the crossings' refinement). The margins
    are the smallest over all crossings (:func:`negative_real_crossings`, :func:`phase_margin`); no
    phase crossing gives GM = inf, no gain crossover PM = inf.
    """
    resp = gain(w)

    def one(freq: float) -> complex:
        return complex(gain(np.array([freq]))[0])

    crossings = negative_real_crossings(at or one, w, resp)
    gm_db = min((-20.0 * math.log10(-re_x) for re_x in crossings), default=math.inf)
    pm_deg, wc = phase_margin(np.abs(resp), np.unwrap(np.angle(resp)), w)
    return gm_db, pm_deg, wc


@dataclass(frozen=True)
class UnitLoop:
    """The discrete no-load loop C P z^-1 at unit gain: what every gain's margins are read from.

    The gain only scales the loop, so its phase, the frequencies where the phase crosses -180 deg
    and the loop's value there are the same for every Kp; :meth:`margins` scales them.

    Attributes:
        num: Numerator in z of the unit-gain loop.
        den: Denominator in z.
        w: Frequency grid [rad/s] (:func:`frequency_grid`).
        mag: |C P z^-1| on the grid.
        phase: Unwrapped phase [rad] on the grid, on the branch that starts near -90 deg.
        negative_real: Real parts (< 0) of the loop where its phase crosses -180 deg (refined on
            the exact response, not the grid).
    """

    num: np.ndarray
    den: np.ndarray
    w: np.ndarray
    mag: np.ndarray
    phase: np.ndarray
    negative_real: tuple[float, ...]

    @classmethod
    def of(cls, drive: DriveParams, control: ControlParams) -> UnitLoop:
        """The unit-gain loop of ``drive`` under ``control``."""
        num, den = open_loop(drive, control)
        w = frequency_grid(control.dt_s)
        z = np.exp(1j * w * control.dt_s)
        resp = np.polyval(num, z) / np.polyval(den, z)
        phase = np.unwrap(np.angle(resp))
        # The loop has one integrator: phase starts near -90 deg; shift the unwrap to that branch.
        phase -= 2.0 * math.pi * np.round((phase[0] + math.pi / 2.0) / (2.0 * math.pi))

        def at(freq: float) -> complex:
            z = complex(math.cos(freq * control.dt_s), math.sin(freq * control.dt_s))
            return complex(np.polyval(num, z) / np.polyval(den, z))

        # Every crossing of the negative real axis (the phase may pass -180 deg, -540 deg, ... when
        # omega_c lies near or beyond Nyquist).
        return cls(num, den, w, np.abs(resp), phase, negative_real_crossings(at, w, resp))

    def margins(self, kp: float) -> Margins:
        """Gain and phase margins and the closed-loop pole radius at gain ``kp`` [V/rad]."""
        # In logarithms: kp * re_x may underflow to zero for a loop of tiny gain (a huge inertia).
        # A zero gain (no gain meets the margins) crosses nothing: infinite margins.
        crossings = self.negative_real if kp > 0.0 else ()
        gm_db = min((-20.0 * (math.log10(kp) + math.log10(-re_x)) for re_x in crossings), default=math.inf)
        # Phase margin: the smallest over every gain crossover.
        pm_deg, wc = phase_margin(kp * self.mag, self.phase, self.w)
        char = np.polyadd(self.den, kp * self.num)
        radius = float(np.max(np.abs(np.roots(char))))
        return Margins(kp, gm_db, pm_deg, wc, radius)


def margins(kp: float, drive: DriveParams, control: ControlParams) -> Margins:
    """Compute gain and phase margins and closed-loop pole radius of the discrete no-load loop."""
    return _unit_loop(drive, control).margins(kp)


#: The smallest gain [V/rad] :func:`max_gain` tries: if it fails the margins, no positive gain is allowed.
MIN_GAIN = 1.0e-6


def _meets(loop: UnitLoop, kp: float, control: ControlParams) -> bool:
    """Whether the loop at gain ``kp`` is stable and meets the required gain and phase margins."""
    m = loop.margins(kp)
    margins_met = m.gain_margin_db >= control.min_gain_margin_db and m.phase_margin_deg >= control.min_phase_margin_deg
    return m.stable and margins_met


def gain_possible(drive: DriveParams, control: ControlParams) -> bool:
    """Whether the loop allows a positive gain (:func:`max_gain` > 0), without the search: one margin evaluation.

    The loop's response is the one the search then scales (cached), so the search later costs no more.
    """
    loop = _loop_key(control)
    return _meets(_unit_loop(drive, loop), MIN_GAIN, loop)


def max_gain(drive: DriveParams, control: ControlParams) -> float:
    """Largest Kp [V/rad] meeting the required gain and phase margins (and stable)."""
    loop = _unit_loop(drive, control)

    def ok(kp: float) -> bool:
        return _meets(loop, kp, control)

    lo, hi = MIN_GAIN, 1.0
    if not ok(lo):
        return 0.0
    while ok(hi) and hi < 1.0e9:
        lo, hi = hi, hi * 2.0
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


# One loop (a discretisation, a frequency response and the refined -180 deg crossings) costs tens
# of milliseconds; every margin evaluation of the search then only scales it.
_unit_loop = functools.lru_cache(maxsize=16)(UnitLoop.of)


#: ControlParams fields that only choose the gain (eq. 11 and the policy), not the loop it is applied to.
GAIN_CHOICE_FIELDS = ("Kp_schedule", "Kp", "Kp_xd", "Kp_table_xd", "Kp_table_gain", "stability_policy")


@functools.cache
def _gain_choice_defaults() -> dict[str, Any]:
    defaults = ControlParams()
    return {f: getattr(defaults, f) for f in GAIN_CHOICE_FIELDS}


def without_gain_choice(control: ControlParams) -> ControlParams:
    """``control`` with the :data:`GAIN_CHOICE_FIELDS` at their defaults (equal for loops differing in gain only)."""
    return dataclasses.replace(control, **_gain_choice_defaults())


def _loop_key(control: ControlParams) -> ControlParams:
    """What the margins depend on: no gain choice, no integral compensation (not in the no-load loop)."""
    return dataclasses.replace(without_gain_choice(control), integral_wi=ControlParams().integral_wi)


# Keyed on the loop alone, a change of the gain schedule (a live `ros2 param set` of control.Kp_xd,
# a sweep over it) reuses the search and the margins.
_max_gain = functools.lru_cache(maxsize=256)(max_gain)
_margins = functools.lru_cache(maxsize=1024)(margins)


def requested_gain(control: ControlParams, scale_rad: float) -> float:
    """Return the scheduled P gain [V/rad] for a reference of order of magnitude scale_rad [rad] (eq. 11)."""
    if not (scale_rad > 0.0 and math.isfinite(scale_rad)):
        msg = f"reference scale x_d = {scale_rad!r} is out of range: expected a finite amplitude > 0 rad"
        raise ConfigError(msg)
    if control.Kp_schedule == "fixed":
        return control.Kp
    if control.Kp_schedule == "paper":
        return control.Kp_xd / scale_rad
    lx = np.log(np.asarray(control.Kp_table_xd))
    lg = np.log(np.asarray(control.Kp_table_gain))
    return float(np.exp(np.interp(math.log(scale_rad), lx, lg)))


@dataclass(frozen=True)
class GainDecision:
    """Outcome of gain scheduling.

    Attributes:
        kp: Gain used [V/rad].
        requested: Gain the schedule asked for [V/rad].
        limit: Largest gain meeting the margins [V/rad].
        clamped: True if ``kp < requested`` because of the margins.
        margins: Margins of the no-load loop at ``kp``.
        tau_q: Q filter time constant the compensation uses [s] (NaN: no observer, or not guarded).
        loop: The whole-loop check at ``kp`` and ``tau_q`` (:func:`~dc_servo_friction.core.loop.check_loop`).
        guard_note: Why the whole-loop guard changed Kp, tau_q or the compensation gain ('' if it did not).
        comp_gain: Compensation gain the guard chose (NaN: ``compensation.gain`` as configured).
    """

    kp: float
    requested: float
    limit: float
    clamped: bool
    margins: Margins
    tau_q: float = math.nan
    loop: LoopCheck | None = None
    guard_note: str = ""
    comp_gain: float = math.nan

    def describe(self) -> str:
        """One line for logs: gain, margins, whether it was clamped and what the whole-loop guard did."""
        m = self.margins
        text = f"Kp = {self.kp:.4g} V/rad (GM {m.gain_margin_db:.1f} dB, PM {m.phase_margin_deg:.1f} deg)"
        if self.clamped and not self.guard_note:
            text += f"; schedule asked {self.requested:.4g} V/rad, clamped to the margin limit {self.limit:.4g}"
        if self.loop is not None:
            gm, pm = self.loop.worst_gain_margin, self.loop.worst_phase_margin
            text += (
                f"; whole loop worst GM {gm.gain_margin_db:.1f} dB ({gm.plant} / {gm.regime}), "
                f"worst PM {pm.phase_margin_deg:.1f} deg ({pm.plant} / {pm.regime})"
            )
        if self.guard_note:
            text += f"; {self.guard_note}"
        return text


def _scheduled(
    drive: DriveParams, control: ControlParams, scale_rad: float
) -> tuple[float, float, float, ControlParams]:
    """(Kp, requested, margin limit [V/rad], the loop's key): what :func:`schedule_gain` and :func:`scheduled_kp` share.

    Raises:
        ConfigError: the policy is ``refuse`` and the scheduled gain violates the margins.
    """
    req = requested_gain(control, scale_rad)
    loop = _loop_key(control)
    limit = _max_gain(drive, loop)
    if req <= limit:
        return req, req, limit, loop
    if control.stability_policy == "refuse":
        m = _margins(req, drive, loop)
        msg = (
            f"scheduled Kp = {req:.4g} V/rad for x_d = {scale_rad:g} rad violates the margins "
            f"(GM {m.gain_margin_db:.1f} dB, PM {m.phase_margin_deg:.1f} deg; required "
            f"{control.min_gain_margin_db:g} dB, {control.min_phase_margin_deg:g} deg): largest allowed Kp is "
            f"{limit:.4g} V/rad (control.stability_policy = refuse)"
        )
        raise ConfigError(msg)
    return limit, req, limit, loop


def scheduled_kp(drive: DriveParams, control: ControlParams, scale_rad: float) -> float:
    """The gain [V/rad] :func:`schedule_gain` decides, without the margins at it.

    Once the loop's margin limit is cached this costs microseconds: a live set compares it
    (core.engine.decision_inputs) inside its callback.

    Raises:
        ConfigError: the policy is ``refuse`` and the scheduled gain violates the margins.
    """
    return _scheduled(drive, control, scale_rad)[0]


@functools.lru_cache(maxsize=64)
def schedule_gain(drive: DriveParams, control: ControlParams, scale_rad: float) -> GainDecision:
    """Schedule Kp for the reference scale and enforce the margins by ``control.stability_policy``.

    Cached (the arguments are frozen): the load-time check, the engine and every node of one
    configuration search the margins once.

    Raises:
        ConfigError: the policy is ``refuse`` and the scheduled gain violates the margins.
    """
    kp, req, limit, loop = _scheduled(drive, control, scale_rad)
    return GainDecision(kp, req, limit, kp < req, _margins(kp, drive, loop))

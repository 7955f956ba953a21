"""Linear discrete-time model of the whole compensated loop, and its stability margins.

The loop as it runs (:mod:`.engine`), with the voltage limit inactive, is linear around rest:

* P: the drive of eq. 4 (true parameters), exact ZOH over one period, the command of sample k
  applied over [t_{k+1}, t_{k+2}] (one period of computation delay);
* Kp, H_R, H_inv: Tustin(H_R H_inv) on Kp (theta_ref - theta) (eqs. 6-7, 11), with the PI
  baseline's integrator where that mode is chosen;
* the observer of eqs. 9-10 (nominal parameters): Q filters on omega, on i_A (``measured``) or on
  u_{k-2} (``command``), and the lead ``compensation.lead_factor`` on the estimate's last step, as in
  :class:`~dc_servo_friction.core.controller.PositionController`.

Two linear regimes of the load torque are checked: *free* (T_load = 0, the no-load model, and
sliding without Stribeck slope) and, with friction enabled, *presliding*, the exact linearisation
of eqs. 1-2 at rest (dz/dt = v, so T_load = sigma0 theta + (sigma1 + alpha2) omega: the bristle
spring whose resonance sqrt(sigma0 / J) a fast observer excites). The loop is broken at the
command u (the actuator): G(z) is the negative-feedback loop gain seen there, so its gain and
phase margins are the whole loop's, and the closed-loop pole radius decides stability.

``lugre_feedforward`` adds a nonlinear model term; its linear loop is checked without that term.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from dc_servo_friction.core.controller import discrete_controller_tf
from dc_servo_friction.core.drive import discretize_linear
from dc_servo_friction.core.filters import QFilter
from dc_servo_friction.core.params import (
    AnalysisParams,
    CompensationParams,
    Config,
    ControlParams,
    DriveParams,
    FrictionParams,
    ReferenceParams,
)
from dc_servo_friction.core.schedule import frequency_grid, horner, response_margins, without_gain_choice

#: Load-torque regimes of the linear check.
REGIMES = ("free", "presliding")


@dataclass(frozen=True)
class LoopMargins:
    """Margins of the whole loop for one plant and regime.

    Attributes:
        plant: Which plant: ``nominal``, ``true`` or the factors of a family corner.
        regime: ``free`` or ``presliding`` (see the module docstring).
        gain_margin_db: Gain margin at the actuator [dB] (inf if the phase never reaches -180 deg).
        phase_margin_deg: Phase margin at the actuator [deg] (inf without a gain crossover).
        max_pole_radius: Largest closed-loop pole magnitude (< 1: stable).
    """

    plant: str
    regime: str
    gain_margin_db: float
    phase_margin_deg: float
    max_pole_radius: float

    @property
    def stable(self) -> bool:
        """True if every closed-loop pole lies inside the unit circle."""
        return self.max_pole_radius < 1.0

    def meets(self, gain_margin_db: float, phase_margin_deg: float) -> bool:
        """True if stable with at least these margins."""
        return self.stable and self.gain_margin_db >= gain_margin_db and self.phase_margin_deg >= phase_margin_deg

    def describe(self) -> str:
        """One line: plant, regime, margins and pole radius."""
        return (
            f"{self.plant} / {self.regime}: GM {self.gain_margin_db:.1f} dB, PM {self.phase_margin_deg:.1f} deg, "
            f"pole radius {self.max_pole_radius:.4f}"
        )


@dataclass(frozen=True)
class LoopCheck:
    """The whole loop checked on the nominal model and the family of plant errors.

    Attributes:
        cases: Margins of every plant and regime; ``cases[0]`` is the nominal model, free.
        plant_error: The family's relative error on R_A, L_A, K_phi and J (0.2: +-20 %).
        ok: True if every case meets the margins required of it (see :func:`check_loop`).
        reason: Why not, naming the worst case ('' when ok).
    """

    cases: tuple[LoopMargins, ...]
    plant_error: float
    ok: bool
    reason: str

    @property
    def worst_gain_margin(self) -> LoopMargins:
        """The case with the smallest gain margin (an unstable case counts as -inf)."""
        return min(self.cases, key=lambda c: c.gain_margin_db if c.stable else -math.inf)

    @property
    def worst_phase_margin(self) -> LoopMargins:
        """The case with the smallest phase margin (an unstable case counts as -inf)."""
        return min(self.cases, key=lambda c: c.phase_margin_deg if c.stable else -math.inf)

    def case(self, plant: str, regime: str = "free") -> LoopMargins | None:
        """The margins of one plant and regime, or None."""
        return next((c for c in self.cases if c.plant == plant and c.regime == regime), None)

    def as_dict(self) -> dict[str, object]:
        """Plain dict for JSON: verdict, worst-case margins and every case."""
        gm, pm = self.worst_gain_margin, self.worst_phase_margin
        return {
            "ok": self.ok,
            "reason": self.reason,
            "plant_error": self.plant_error,
            "worst_gain_margin_db": gm.gain_margin_db if gm.stable else -math.inf,
            "worst_gain_margin_case": f"{gm.plant} / {gm.regime}",
            "worst_phase_margin_deg": pm.phase_margin_deg if pm.stable else -math.inf,
            "worst_phase_margin_case": f"{pm.plant} / {pm.regime}",
            "max_pole_radius": max(c.max_pole_radius for c in self.cases),
            "cases": [c.__dict__ for c in self.cases],
        }


def _ss(b: list[float], a: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """State-space (A, B, C, D) of the discrete b(z)/a(z)."""
    from scipy import signal  # not at import (core.filters)

    am, bm, cm, dm = signal.tf2ss(b, a)
    return np.atleast_2d(am), np.atleast_2d(bm), np.atleast_2d(cm), np.atleast_2d(dm)


@lru_cache(maxsize=256)
def _controller_ss(nominal: DriveParams, control: ControlParams) -> tuple[np.ndarray, ...]:
    """State-space of Tustin(H_R H_inv) at the control period (the controller's own coefficients)."""
    b, a = discrete_controller_tf(nominal, control)
    return _ss(list(b), list(a))


@lru_cache(maxsize=1024)
def _plant_rows(plant: DriveParams, stiffness: float, damping: float, dt_s: float) -> np.ndarray:
    """[Phi | Gamma_u | Gamma_T] of the drive with a linear load over one period."""
    return np.asarray(discretize_linear(plant, damping, dt_s, stiffness))


@lru_cache(maxsize=256)
def _q_matrices(tau_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of the controller's Q filter, outputs (Q x, s Q x, s^2 Q x)."""
    # The flat layout of QFilter.coefficients (see qfilter_update): C (3x2), D (3), A (2x2), B (2).
    k = np.asarray(QFilter(tau_s, dt_s).coefficients)
    return k[9:13].reshape(2, 2), k[13:15].reshape(2, 1), k[0:6].reshape(3, 2), k[6:9].reshape(3, 1)


def _blocks(n: int, parts: dict[str, int]) -> dict[str, slice]:
    out, start = {}, n
    for name, size in parts.items():
        out[name] = slice(start, start + size)
        start += size
    return out


def loop_matrices(
    plant: DriveParams,
    load: tuple[float, float],
    nominal: DriveParams,
    control: ControlParams,
    compensation: CompensationParams,
    *,
    kp: float,
    tau_q: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (A, B, C) of the loop broken at the command: X' = A X + B v, u = C X; closed by v = u.

    Args:
        plant: The true drive (P).
        load: Linear load torque T_load = load[0] theta + load[1] omega [N*m/rad, N*m*s/rad].
        nominal: The controller's view of the drive (H_inv, eq. 9).
        control: Rate, H_R, H_inv and the PI corner.
        compensation: Mode, source and gain of the compensation.
        kp: P gain [V/rad].
        tau_q: Q filter time constant [s] of the compensation.
    """
    dt = control.dt_s
    mode = compensation.mode
    stiffness, damping = load
    rows = _plant_rows(plant, stiffness, damping, dt)
    phi, gam = rows[:, :3], rows[:, 3]
    ac, bc, cc, dc = _controller_ss(nominal, control)
    observer = mode in ("inverse_model", "model_following")
    parts = {"d1": 1, "d2": 1, "c": ac.shape[0], "int": 1 if mode == "integral" else 0}
    if observer:
        parts.update(qw=2, qi=2, qu=2, last=1 if mode == "inverse_model" else 0)
    blk = _blocks(3, parts)
    n = 3 + sum(parts.values())
    a = np.zeros((n, n))
    b = np.zeros((n, 1))
    out = np.zeros((1, n))
    p, d1, d2, c = slice(0, 3), blk["d1"], blk["d2"], blk["c"]
    a[p, p] = phi
    a[p, d1] = gam.reshape(3, 1)
    b[d1, 0] = 1.0
    a[d2, d1] = 1.0
    # P input: Kp (theta_ref - theta [+ integral]); theta_ref = 0 around rest.
    p_in = np.zeros((1, n))
    p_in[0, 0] = -kp
    if mode == "integral":
        # The controller adds wi e dt to the integral before it uses it: p_in = Kp ((1 + wi dt) e + I_k).
        i_ = blk["int"]
        a[i_, i_] = 1.0
        a[i_, 0] = -control.integral_wi * dt
        p_in[0, 0] = -kp * (1.0 + control.integral_wi * dt)
        p_in[0, i_] = kp
    a[c, :] += bc @ p_in
    a[c, c] += ac
    out += cc @ np.eye(ac.shape[0], n, blk["c"].start) + dc @ p_in
    if observer:
        aq, bq, cq, dq = _q_matrices(tau_q, dt)
        g = compensation.gain
        k = nominal.J / nominal.K_phi
        ra, la, kf = nominal.R_A, nominal.L_A, nominal.K_phi
        measured = mode == "model_following" or compensation.u_hat_source == "measured"

        def filt(name: str, source: np.ndarray) -> np.ndarray:
            """Wire one Q filter on the state row ``source``; return its three outputs as rows of X."""
            s = blk[name]
            a[s, :] += bq @ source
            a[s, s] += aq
            return np.asarray(cq @ np.eye(2, n, s.start) + dq @ source)

        unit = np.eye(n)
        qw = filt("qw", unit[1:2])
        if measured:
            qi = filt("qi", unit[2:3])
            u_hat = ra * qi[0] + la * qi[1] + kf * qw[0]
        else:
            u_hat = filt("qu", unit[d2])[0]
        # model_following: theta_0, omega_0, i_A0 come from the reference alone, so around rest they are 0.
        if mode == "model_following":
            out[0] += g * u_hat
        else:
            # The estimate, then the lead on its last step (the state ``last`` holds the previous estimate).
            estimate = u_hat - (ra * k * qw[1] + la * k * qw[2] + kf * qw[0])
            lead = compensation.lead_factor * 2.0 * tau_q / dt
            a[blk["last"], :] += estimate
            out[0] += g * ((1.0 + lead) * estimate - lead * unit[blk["last"].start])
    return a, b, out


def _margins_of(a: np.ndarray, closed_poles: np.ndarray, dt_s: float) -> tuple[float, float]:
    """(GM [dB], PM [deg]) of the loop (A, B, C) closed by v = u (positive feedback of C X).

    ``closed_poles`` are the eigenvalues of A + B C. The negative-feedback loop gain is
    G = -C (zI - A)^-1 B, and det(zI - A - B C) = det(zI - A) (1 + G), so G = (p_cl - p_A) / p_A with
    the characteristic polynomials p_cl of A + B C and p_A of A: one transfer function, evaluated by
    polyval (a batched solve per frequency costs 100x more).
    """
    den = np.poly(a).real
    num = np.poly(closed_poles).real - den
    num_l, den_l = num.tolist(), den.tolist()

    def gain(w: np.ndarray) -> np.ndarray:
        z = np.exp(1j * np.asarray(w, float) * dt_s)
        return np.asarray(np.polyval(num, z) / np.polyval(den, z))

    def at(w: float) -> complex:
        z = complex(math.cos(w * dt_s), math.sin(w * dt_s))
        return horner(num_l, z) / horner(den_l, z)

    gm, pm, _ = response_margins(gain, frequency_grid(dt_s, coarse=True), at)
    return gm, pm


def family(nominal: DriveParams, plant_error: float) -> list[tuple[str, DriveParams]]:
    """The plants of the error family: every corner of (1 +- plant_error) on R_A, L_A, K_phi and J."""
    out = []
    for signs in itertools.product((-1.0, 1.0), repeat=4):
        f = [1.0 + s * plant_error for s in signs]
        name = " ".join(f"{k}x{v:g}" for k, v in zip(("R_A", "L_A", "K_phi", "J"), f, strict=True))
        out.append(
            (
                name,
                replace(
                    nominal,
                    R_A=nominal.R_A * f[0],
                    L_A=nominal.L_A * f[1],
                    K_phi=nominal.K_phi * f[2],
                    J=nominal.J * f[3],
                ),
            )
        )
    return out


def _loads(friction: FrictionParams) -> list[tuple[str, tuple[float, float]]]:
    loads = [("free", (0.0, 0.0))]
    if friction.enabled:
        loads.append(("presliding", (friction.sigma0, friction.sigma1 + friction.alpha2)))
    return loads


@lru_cache(maxsize=4096)
def _matrices(
    plant: DriveParams, regime: str, config: Config, kp: float, tau_q: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    load = dict(_loads(config.friction))[regime]
    return loop_matrices(plant, load, config.nominal_drive, config.control, config.compensation, kp=kp, tau_q=tau_q)


@lru_cache(maxsize=4096)
def _closed_poles(plant: DriveParams, regime: str, config: Config, kp: float, tau_q: float) -> np.ndarray:
    """Closed-loop poles (eigenvalues of A + B C) of one case."""
    a, b, c = _matrices(plant, regime, config, kp, tau_q)
    return np.linalg.eigvals(a + b @ c)


def _radius(plant: DriveParams, regime: str, config: Config, kp: float, tau_q: float) -> float:
    """Closed-loop pole radius of one case: the cheap half of :func:`_case`, which the searches ask first."""
    return float(np.max(np.abs(_closed_poles(plant, regime, config, kp, tau_q))))


@lru_cache(maxsize=4096)
def _case(  # noqa: PLR0917 - a cache key
    plant: DriveParams, regime: str, config: Config, kp: float, tau_q: float, name: str
) -> LoopMargins:
    poles = _closed_poles(plant, regime, config, kp, tau_q)
    gm, pm = _margins_of(_matrices(plant, regime, config, kp, tau_q)[0], poles, config.control.dt_s)
    return LoopMargins(name, regime, gm, pm, float(np.max(np.abs(poles))))


def _case_meets(  # noqa: PLR0917
    config: Config, plant: DriveParams, regime: str, kp: float, tau_q: float, name: str, *, first: bool
) -> bool:
    """Whether one case meets its margins; an unstable case fails without its margins computed."""
    if _radius(plant, regime, config, kp, tau_q) >= 1.0:
        return False
    return _meets(config, _case(plant, regime, config, kp, tau_q, name), first=first)


def nominal_ok(config: Config, kp: float, tau_q: float) -> bool:
    """True if the nominal model, free, meets ``control.min_gain_margin_db`` and ``min_phase_margin_deg``."""
    return _case_meets(config, config.nominal_drive, "free", kp, tau_q, "nominal", first=True)


@lru_cache(maxsize=64)
def loop_key(config: Config) -> Config:
    """The part of config the loop depends on: the caches' key (cached: a live set compares two in its callback).

    Reset to their defaults: the reference and the analysis, the gain choice (the schedule's fields but
    ``control.stability_policy``), the drive's limits, external torque and sub-steps, the friction's Fc,
    Fs and vs (the presliding regime is sigma0, sigma1 and alpha2 alone), and the compensation of a mode
    without observer. A sweep over those, or a live set of ``control.Kp_xd``, reuses one check.
    """
    comp = config.compensation
    if comp.mode not in ("inverse_model", "model_following"):
        comp = CompensationParams(mode="none")
    d, f = DriveParams(), FrictionParams()
    drive = replace(
        config.drive,
        voltage_limit=d.voltage_limit,
        current_limit=d.current_limit,
        external_torque=d.external_torque,
        substeps=d.substeps,
    )
    friction = replace(config.friction, Fc=f.Fc, Fs=f.Fs, vs=f.vs)
    # The gain choice gives the Kp the check is called with; the policy decides clamp or refuse.
    control = replace(without_gain_choice(config.control), stability_policy=config.control.stability_policy)
    return replace(
        config,
        drive=drive,
        friction=friction,
        control=control,
        reference=ReferenceParams(),
        analysis=AnalysisParams(),
        compensation=comp,
    )


def _plan(config: Config) -> list[tuple[str, DriveParams, str]]:
    """(name, plant, regime) of every case, the nominal model free first."""
    nominal = config.nominal_drive
    plants = [("nominal", nominal)]
    if config.drive != nominal:
        plants.append(("true", config.drive))
    plants += family(nominal, config.control.plant_error)
    return [(name, plant, regime) for name, plant in plants for regime, _ in _loads(config.friction)]


#: Tolerance on the nominal margins [dB, deg]: this check's frequency grid is coarser than the gain
#: schedule's, so a gain at the schedule's margin limit reads a few hundredths off it here.
NOMINAL_TOLERANCE = 0.05


def _meets(config: Config, case: LoopMargins, *, first: bool) -> bool:
    ctrl = config.control
    if first:
        return case.meets(ctrl.min_gain_margin_db - NOMINAL_TOLERANCE, ctrl.min_phase_margin_deg - NOMINAL_TOLERANCE)
    return case.meets(ctrl.family_min_gain_margin_db, -math.inf)


def passes(config: Config, kp: float, tau_q: float) -> bool:
    """Whether :func:`check_loop` would pass, stopping at the first failing case (the guard's search)."""
    return all(
        _case_meets(config, plant, regime, kp, tau_q, name, first=j == 0)
        for j, (name, plant, regime) in enumerate(_plan(config))
    )


def check_loop(config: Config, kp: float, tau_q: float) -> LoopCheck:
    """Check the whole loop at gain kp [V/rad] and Q time constant tau_q [s] (see :func:`_check_loop`)."""
    return _check_loop(loop_key(config), kp, tau_q)


@lru_cache(maxsize=4096)
def _check_loop(config: Config, kp: float, tau_q: float) -> LoopCheck:
    """Check the whole loop at gain kp [V/rad] and Q time constant tau_q [s].

    Required: the nominal model, free, meets ``control.min_gain_margin_db`` and
    ``control.min_phase_margin_deg``; every other case (the nominal model in presliding, the true
    plant, the corners of the ``control.plant_error`` family, each free and presliding) is stable
    with a gain margin of at least ``control.family_min_gain_margin_db``. Phase margins of those
    cases are reported, not required: around the observer's slow pole they are small and say little.
    """
    ctrl = config.control
    cases = [_case(plant, regime, config, kp, tau_q, name) for name, plant, regime in _plan(config)]
    failed = [c for j, c in enumerate(cases) if not _meets(config, c, first=j == 0)]
    reason = ""
    if failed:
        worst = max(failed, key=lambda c: (c.max_pole_radius >= 1.0, -c.gain_margin_db))
        reason = (
            f"{len(failed)} of {len(cases)} loop cases miss their margins, worst {worst.describe()} (required: "
            f"nominal GM >= {ctrl.min_gain_margin_db:g} dB and PM >= {ctrl.min_phase_margin_deg:g} deg; "
            f"presliding and the +-{100 * ctrl.plant_error:g} % family stable with GM >= "
            f"{ctrl.family_min_gain_margin_db:g} dB)"
        )
    return LoopCheck(tuple(cases), ctrl.plant_error, not failed, reason)

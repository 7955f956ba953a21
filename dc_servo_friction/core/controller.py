"""Position controller with the paper's friction compensation (eqs. 6, 7, 9-11) and the baselines.

Per sample k (all inputs are samples of measured signals, no friction information):

    e_k      = theta_ref,k - theta_k
    u_ctrl,k = C(z) [Kp e_k]               C = Tustin(H_R H_inv), see :mod:`.schedule`
    u_k      = sat(u_ctrl,k + u_comp,k)     |u| <= drive.voltage_limit

Compensation modes (``compensation.mode``):

* ``none``: u_comp = 0 (the paper's "without compensation").
* ``inverse_model``: eqs. 9-10 with the no-load states evaluated along the measured motion,
  omega_0 = omega_hat and i_A0 = (J/K_phi) d omega_hat/dt:

      u_comp = Q[u_hat_A] - Q[u_A0] = (R_A + L_A s) Q[i_hat - (J/K_phi) s omega_hat]

  i.e. a voltage-domain disturbance observer; Q(s) = 1/(tau_q s + 1)^2 makes every derivative
  proper (:class:`~dc_servo_friction.core.filters.QFilter`).
  The estimate d_k = Q[u_hat_A] - Q[u_A0] lags the disturbance by about 2 tau_q (1 - Q(s) = 2 tau_q s
  + O(s^2)); that lag acts as a viscous term of (R_A / K_phi) sigma 2 tau_q against any stiff load,
  which in presliding (the bristle spring) is far larger than Kp. ``compensation.lead_factor`` = lambda
  applies the lead a = lambda 2 tau_q on the estimate's last step, u_comp = gain (d_k + (a / dt)
  (d_k - d_{k-1})), which cancels that first-order lag for lambda = 1 (0: the paper's eq. 10). The
  lead is built from the same measured signals; whether a tau_q and lead keep the loop stable is
  decided by the whole-loop check (:mod:`.loop`, :mod:`.guard`).
  With ``u_hat_source = command``, u_hat_A is the voltage the drive applied over the period that
  ended at the sample instead of eq. 9 on the measured current: eq. 9 on the true drive
  reconstructs exactly that voltage, but with a wrong R_A the measured form closes a positive loop
  of DC gain R_A,nominal / R_A around the command (see README). The drive reports that voltage with
  every sample (``applied`` of :meth:`PositionController.step`); only without that report the
  controller takes its own command u_{k-2} (equal to it while every command is applied in time).
  Since the observer only ever sees voltages that were applied, a drive that holds 0 V (safe
  state, blocked) shows it 0 V: nothing unapplied is integrated, so there is nothing to wind up.
* ``model_following``: eqs. 9-10 with (i_A0, omega_0) from the no-load model that runs the same
  loop on the same reference (Fig. 1, upper half), both voltages through the same Q filter.
  Since u_hat_A reconstructs the applied voltage, this closes an integrator on u_ctrl - u_A0,
  i.e. integral action of gain about 1/(2 tau) on theta_0 - theta; with the inverse_model's fast
  Q it is unstable, so it has its own ``tau_q_model_following`` (default 50 ms, stable).
  Without a model sample (model lost) u_comp fades to 0 with time constant ``FALLBACK_TAU_S``,
  so the voltage never jumps by more than |u_comp| dt / FALLBACK_TAU_S per period.
* ``integral``: PI baseline, Kp (1 + omega_i / s) before the filter, with conditional integration
  (no integration while the output saturates in the error's direction: no windup).
* ``lugre_feedforward``: model-based baseline of the paper's introduction: a LuGre model driven by
  the measured velocity predicts F; u_comp = R_A F / K_phi. Its belief is ``config.friction``
  (scaled by ``compensation.lugre_factor``): with ``friction.enabled = false`` it believes there is
  no friction and u_comp = 0.

After a gap in the samples it receives (a stalled controller, a drive that skipped periods) the
controller resumes from the present state (:meth:`PositionController.resume`): every filter
restarts in its steady state for the present measurements, so the output is the control law of
the present error, not the continuation of a state that is seconds old.

Eq. 9 is :func:`eq9_voltage` (:func:`armature_voltage` on a parameter set); every mode and the
no-load model use that one function. One sample of every mode is the kernel :func:`controller_step`
(:mod:`dc_servo_friction.core.kernel`): the class calls it as plain Python, the offline engine's
compiled loop calls it compiled.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace
from typing import NamedTuple

from dc_servo_friction.core.filters import DiscreteTF, QFilter, qfilter_update, tf_update, tustin_tf
from dc_servo_friction.core.kernel import Coefficients, State, kernel
from dc_servo_friction.core.lugre import LuGreObserver, observer_update
from dc_servo_friction.core.names import COMPENSATION_MODES
from dc_servo_friction.core.params import Config, ControlParams, DriveParams
from dc_servo_friction.core.schedule import GainDecision, controller_tf

#: The compensation modes (:data:`~dc_servo_friction.core.names.COMPENSATION_MODES`).
MODES = COMPENSATION_MODES
#: Fade-out time constant of u_comp when the no-load model is lost [s].
FALLBACK_TAU_S = 0.05

# Mode codes of controller_step: the index of each mode in COMPENSATION_MODES, as floats.
_INVERSE = float(MODES.index("inverse_model"))
_FOLLOWING = float(MODES.index("model_following"))
_INTEGRAL = float(MODES.index("integral"))
_LUGRE = float(MODES.index("lugre_feedforward"))
#: Length of the controller state vector of :func:`controller_step`.
STATE_SIZE = 13


@kernel
def eq9_voltage(  # noqa: PLR0917 - kernels take their floats positionally
    r_a: float, l_a: float, k_phi: float, current: float, current_rate: float, omega: float
) -> float:
    """Eq. 9: u_A = R_A i_A + L_A di_A/dt + K_phi omega [V] from [ohm], [H], [N*m/A], [A], [A/s], [rad/s]."""
    return r_a * current + l_a * current_rate + k_phi * omega


def armature_voltage(drive: DriveParams, current: float, current_rate: float, omega: float) -> float:
    """Eq. 9: u_A = R_A i_A + L_A di_A/dt + K_phi omega [V] from [A], [A/s], [rad/s]."""
    return eq9_voltage(drive.R_A, drive.L_A, drive.K_phi, current, current_rate, omega)


@kernel
def controller_step(  # noqa: PLR0917 - the kernel takes every signal and vector positionally
    k: tuple[float, ...],
    kq: tuple[float, ...],
    kl: tuple[float, ...],
    cb: Coefficients,
    ca: Coefficients,
    cs: State,
    s: State,
    reference: float,
    theta: float,
    omega: float,
    current: float,
    model_omega: float,
    model_current: float,
    has_model: bool,
) -> tuple[float, float, float, float, bool, bool]:
    """One sample of :class:`PositionController` (every mode; see the module docstring).

    Args:
        k: Scalars (:meth:`PositionController.coefficients` layout: mode code, Kp, dt, voltage
            limit, compensation gain, command source, fade factor, LuGre on, omega_i, R_A, L_A,
            K_phi, J / K_phi, lead a / dt).
        kq: Q filter coefficients (:func:`~dc_servo_friction.core.filters.qfilter_update`).
        kl: LuGre observer coefficients (:func:`~dc_servo_friction.core.lugre.observer_update`).
        cb: Numerator of C(z).
        ca: Denominator of C(z).
        cs: State of C(z) (updated in place).
        s: Controller state (updated in place): Q states of current, omega and command (two each),
            LuGre z, integral, last u_comp, u_{k-1}, u_{k-2}, sign of the last saturation, last
            estimate d_{k-1} of inverse_model (NaN: none yet after a resume).
        reference: theta_ref [rad].
        theta: Measured position [rad].
        omega: Measured velocity [rad/s].
        current: Measured armature current [A].
        model_omega: omega_0 of the no-load model [rad/s].
        model_current: i_A0 of the no-load model [A].
        has_model: False if the no-load model is lost (model_following fades out).

    Returns:
        (voltage, u_ctrl, u_comp, error, saturated, fallback): the fields of :class:`ControlOutput`.
    """
    mode, kp, dt, lim, comp_gain, command_source, fade, lugre_on, wi, r_a, l_a, k_phi, j_per_k, lead = k
    error = reference - theta
    p_in = kp * error
    fallback = False
    if mode == _INTEGRAL:
        # Conditional integration: hold the integral while the last output saturated this way.
        if not (s[11] * error > 0.0):
            s[7] += wi * error * dt
        p_in = kp * (error + s[7])
    u_ctrl = tf_update(cb, ca, cs, p_in)
    u_comp = 0.0
    if mode == _INVERSE:
        s[2], s[3], qw, dqw, ddqw = qfilter_update(kq, s[2], s[3], omega)
        if command_source > 0.0:
            s[4], s[5], u_hat, _, _ = qfilter_update(kq, s[4], s[5], s[10])
        else:
            s[0], s[1], qi, dqi, _ = qfilter_update(kq, s[0], s[1], current)
            u_hat = eq9_voltage(r_a, l_a, k_phi, qi, dqi, qw)
        u_a0 = eq9_voltage(r_a, l_a, k_phi, j_per_k * dqw, j_per_k * ddqw, qw)
        estimate = u_hat - u_a0
        # The lead extrapolates the estimate by its last step (none on the first sample after a resume).
        last = s[12] if math.isfinite(s[12]) else estimate
        s[12] = estimate
        u_comp = comp_gain * (estimate + lead * (estimate - last))
    elif mode == _FOLLOWING:
        if not has_model:
            fallback = True
            u_comp = s[8] * fade
        else:
            # Eq. 9 and Q are linear, so Q[u_hat_A] - Q[u_A0] is eq. 9 applied to the filtered
            # differences i - i_A0 and omega - omega_0: one filter pass instead of two.
            s[0], s[1], qi, dqi, _ = qfilter_update(kq, s[0], s[1], current - model_current)
            s[2], s[3], qw, _, _ = qfilter_update(kq, s[2], s[3], omega - model_omega)
            u_comp = comp_gain * eq9_voltage(r_a, l_a, k_phi, qi, dqi, qw)
    elif mode == _LUGRE and lugre_on > 0.0:
        s[6], f_hat = observer_update(kl, s[6], omega)
        u_comp = r_a * f_hat / k_phi
    s[8] = u_comp
    u = u_ctrl + u_comp
    saturated = False
    if not math.isfinite(u):
        u, saturated = 0.0, True
    elif u > lim:
        u, saturated = lim, True
    elif u < -lim:
        u, saturated = -lim, True
    s[11] = math.copysign(1.0, u) if saturated else 0.0
    s[10], s[9] = s[9], u  # u_{k-2} <- u_{k-1} (applied over the period ending at the next sample)
    return u, u_ctrl, u_comp, error, saturated, fallback


class ControlOutput(NamedTuple):
    """One controller output.

    Attributes:
        voltage: Command u_A after the limit [V].
        u_ctrl: Output of P -> H_R -> H_inv [V].
        u_comp: Friction compensation [V] (eq. 10, or the baseline's term).
        error: Tracking error theta_ref - theta [rad].
        saturated: True if the voltage limit clipped the command.
        fallback: True if model_following had no model sample and is fading out.
    """

    voltage: float
    u_ctrl: float
    u_comp: float
    error: float
    saturated: bool
    fallback: bool = False


@functools.lru_cache(maxsize=256)
def discrete_controller_tf(drive: DriveParams, control: ControlParams) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(b, a) of C(z) = Tustin(H_R H_inv) for the nominal drive, as the controller runs it."""
    # The scipy design costs more than a compiled run; sweeps and mode comparisons build many
    # controllers of the same (frozen, hashable) nominal drive, so each design is made once.
    b, a = tustin_tf(*controller_tf(drive, control), control.dt_s)
    return tuple(b), tuple(a)


class PositionController:
    """P (scheduled gain) -> H_R -> H_inv plus compensation; see the module docstring."""

    def __init__(
        self,
        config: Config,
        kp: float,
        mode: str | None = None,
        *,
        tau_q: float = math.nan,
        comp_gain: float = math.nan,
    ) -> None:
        """Create the controller at rest.

        Args:
            config: Validated configuration; the controller uses the nominal drive.
            kp: P gain [V/rad], normally from :func:`~dc_servo_friction.core.engine.gain_for`.
            mode: Compensation mode (default ``config.compensation.mode``).
            tau_q: Q filter time constant [s], normally the guarded ``GainDecision.tau_q``; NaN takes the
                configured one of the mode.
            comp_gain: Compensation gain, normally the guarded ``GainDecision.comp_gain``; NaN takes
                ``compensation.gain``.
        """
        mode = config.compensation.mode if mode is None else mode
        if mode not in MODES:
            msg = f"compensation.mode = {mode!r} is not allowed: expected one of {', '.join(MODES)}"
            raise ValueError(msg)
        if not (kp > 0.0 and math.isfinite(kp)):
            msg = f"Kp = {kp!r} is out of range: expected a finite gain > 0 V/rad"
            raise ValueError(msg)
        self.config = config
        self.mode = mode
        self.kp = kp
        self.drive = config.nominal_drive
        self.dt_s = config.control.dt_s
        self.voltage_limit = config.drive.voltage_limit
        self.comp_gain = comp_gain if math.isfinite(comp_gain) else config.compensation.gain
        self._c = DiscreteTF(*discrete_controller_tf(self.drive, config.control))
        comp = config.compensation
        if not math.isfinite(tau_q):
            tau_q = comp.tau_q_model_following if mode == "model_following" else comp.tau_q
        #: The Q filter time constant [s] this controller runs with.
        self.tau_q = tau_q
        #: The Q filter's coefficients (current, omega and command share them; their states are in ``state``).
        self._q_rest = QFilter(tau_q, self.dt_s)  # its steady states restart the Q states (resume)
        self.q_coefficients = self._q_rest.coefficients
        lf = config.compensation.lugre_factor
        fr = config.friction
        #: The LuGre observer's coefficients (its z is in ``state``).
        self.lugre_coefficients = LuGreObserver(
            replace(fr, Fc=fr.Fc * lf, Fs=fr.Fs * lf, alpha2=fr.alpha2 * lf), self.dt_s
        ).coefficients
        d = self.drive
        #: The scalars of :func:`controller_step`.
        self.coefficients = (
            float(MODES.index(mode)),
            kp,
            self.dt_s,
            self.voltage_limit,
            self.comp_gain,
            1.0 if comp.u_hat_source == "command" else 0.0,
            math.exp(-self.dt_s / FALLBACK_TAU_S),
            1.0 if fr.enabled else 0.0,
            config.control.integral_wi,
            d.R_A,
            d.L_A,
            d.K_phi,
            d.J / d.K_phi,
            comp.lead_factor * 2.0 * tau_q / self.dt_s,
        )
        #: The state vector of :func:`controller_step`.
        self.state = [0.0] * STATE_SIZE
        self.reset()

    @classmethod
    def guarded(cls, config: Config, decision: GainDecision) -> PositionController:
        """The controller a gain decision asks for: its Kp, and the whole-loop guard's tau_q and compensation gain."""
        return cls(config, decision.kp, tau_q=decision.tau_q, comp_gain=decision.comp_gain)

    @property
    def tf(self) -> DiscreteTF:
        """C(z) = Tustin(H_R H_inv): its coefficients and state."""
        return self._c

    def reset(self) -> None:
        """Forget all filter and integrator states (after a drive restart: no stale integral)."""
        self._c.reset()
        self.state[:] = [0.0] * STATE_SIZE

    def resume(  # noqa: PLR0917 - the same signals as step()
        self,
        reference: float,
        theta: float,
        omega: float,
        current: float,
        applied: float | None = None,
        model_omega: float | None = None,
        model_current: float | None = None,
    ) -> None:
        """Restart every filter in its steady state for the present sample (after a gap).

        C(z) restarts at rest for the present P input Kp e (its output is then Kp e: unity DC gain),
        the Q filters at the present omega, current and applied voltage (derivatives zero), the
        LuGre observer at rest. The integral of the PI baseline is kept (it is the estimate of a
        constant disturbance, and it did not move while no sample came). Call it before
        :meth:`step` of the first sample after the gap, with the same arguments.
        """
        st = self.state
        error = reference - theta
        p_in = self.kp * (error + st[7]) if self.mode == "integral" else self.kp * error
        self._c.reset(p_in if math.isfinite(p_in) else 0.0)
        u = 0.0 if applied is None or not math.isfinite(applied) else applied
        if self.mode == "model_following" and model_omega is not None and model_current is not None:
            values = (current - model_current, omega - model_omega, u)
        else:
            values = (current, omega, u)
        q = self._q_rest
        for j, value in enumerate(values):  # Q states of current, omega, command: slots 0-1, 2-3, 4-5
            q.reset(value)
            st[2 * j], st[2 * j + 1] = q.x0, q.x1
        st[6] = 0.0  # LuGre observer at rest
        st[12] = math.nan  # no lead on the first estimate after the gap
        st[9] = st[10] = u
        st[11] = 0.0

    def step(  # noqa: PLR0917 - one positional float per measured signal, called at 1 kHz
        self,
        reference: float,
        theta: float,
        omega: float,
        current: float,
        model_omega: float | None = None,
        model_current: float | None = None,
        applied: float | None = None,
    ) -> ControlOutput:
        """Compute the command for one sample.

        Args:
            reference: theta_ref [rad].
            theta: Measured position [rad].
            omega: Measured velocity [rad/s].
            current: Measured armature current [A].
            model_omega: omega_0 of the no-load model [rad/s] (model_following; None if lost).
            model_current: i_A0 of the no-load model [A] (model_following; None if lost).
            applied: Voltage the drive applied over the period that ended at this sample [V], as
                the drive reports it; None: the controller's own command u_{k-2} stands for it.
        """
        if applied is not None and math.isfinite(applied):
            self.state[10] = applied  # u_hat_A of the command source: what the drive applied
        has_model = model_omega is not None and model_current is not None
        return ControlOutput(
            *controller_step(
                self.coefficients,
                self.q_coefficients,
                self.lugre_coefficients,
                self._c.b,
                self._c.a,
                self._c.state,
                self.state,
                reference,
                theta,
                omega,
                current,
                model_omega if model_omega is not None else 0.0,
                model_current if model_current is not None else 0.0,
                has_model,
            )
        )

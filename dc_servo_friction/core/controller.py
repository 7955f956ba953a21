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
  With ``u_hat_source = command``, u_hat_A is the voltage commanded over the period that ended at
  the sample (u_{k-2} under the one-period delay) instead of eq. 9 on the measured current: eq. 9
  on the true drive reconstructs exactly that voltage, but with a wrong R_A the measured form
  closes a positive loop of DC gain R_A,nominal / R_A around the command (see README).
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

Eq. 9 is :func:`armature_voltage`; every mode and the no-load model use that one function.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

from dc_servo_friction.core.filters import DiscreteTF, QFilter, tustin_tf
from dc_servo_friction.core.lugre import LuGreObserver
from dc_servo_friction.core.names import COMPENSATION_MODES
from dc_servo_friction.core.params import Config, DriveParams
from dc_servo_friction.core.schedule import controller_tf

#: The compensation modes (:data:`~dc_servo_friction.core.names.COMPENSATION_MODES`).
MODES = COMPENSATION_MODES
#: Fade-out time constant of u_comp when the no-load model is lost [s].
FALLBACK_TAU_S = 0.05


def armature_voltage(drive: DriveParams, current: float, current_rate: float, omega: float) -> float:
    """Eq. 9: u_A = R_A i_A + L_A di_A/dt + K_phi omega [V] from [A], [A/s], [rad/s]."""
    return drive.R_A * current + drive.L_A * current_rate + drive.K_phi * omega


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


class PositionController:
    """P (scheduled gain) -> H_R -> H_inv plus compensation; see the module docstring."""

    def __init__(self, config: Config, kp: float, mode: str | None = None) -> None:
        """Create the controller at rest.

        Args:
            config: Validated configuration; the controller uses the nominal drive.
            kp: P gain [V/rad], normally from :func:`~dc_servo_friction.core.schedule.schedule_gain`.
            mode: Compensation mode (default ``config.compensation.mode``).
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
        self.comp_gain = config.compensation.gain
        num, den = controller_tf(self.drive, config.control)
        b, a = tustin_tf(num, den, self.dt_s)
        self._c = DiscreteTF(b, a)
        comp = config.compensation
        tau_q = comp.tau_q_model_following if mode == "model_following" else comp.tau_q
        self._q_current = QFilter(tau_q, self.dt_s)
        self._q_omega = QFilter(tau_q, self.dt_s)
        self._q_command = QFilter(tau_q, self.dt_s)
        self._command_source = config.compensation.u_hat_source == "command"
        self._fade = math.exp(-self.dt_s / FALLBACK_TAU_S)
        lf = config.compensation.lugre_factor
        fr = config.friction
        self._lugre = LuGreObserver(replace(fr, Fc=fr.Fc * lf, Fs=fr.Fs * lf, alpha2=fr.alpha2 * lf), self.dt_s)
        self._lugre_on = fr.enabled
        self._wi = config.control.integral_wi
        self.reset()

    def reset(self) -> None:
        """Forget all filter and integrator states (after a drive restart: no stale integral)."""
        self._c.reset()
        self._q_current.reset()
        self._q_omega.reset()
        self._q_command.reset()
        self._lugre.reset()
        self._integral = 0.0
        self._u_comp = 0.0
        self._u_prev1 = 0.0  # u_{k-1}: applied over [t_k, t_k+1]
        self._u_prev2 = 0.0  # u_{k-2}: applied over [t_k-1, t_k], the period that ended at sample k
        self._last_saturation = 0.0

    def step(  # noqa: PLR0917 - one positional float per measured signal, called at 1 kHz
        self,
        reference: float,
        theta: float,
        omega: float,
        current: float,
        model_omega: float | None = None,
        model_current: float | None = None,
    ) -> ControlOutput:
        """Compute the command for one sample.

        Args:
            reference: theta_ref [rad].
            theta: Measured position [rad].
            omega: Measured velocity [rad/s].
            current: Measured armature current [A].
            model_omega: omega_0 of the no-load model [rad/s] (model_following; None if lost).
            model_current: i_A0 of the no-load model [A] (model_following; None if lost).
        """
        error = reference - theta
        p_in = self.kp * error
        mode = self.mode
        fallback = False
        if mode == "integral":
            # Conditional integration: hold the integral while the last output saturated this way.
            if not (self._last_saturation * error > 0.0):
                self._integral += self._wi * error * self.dt_s
            p_in = self.kp * (error + self._integral)
        u_ctrl = self._c.update(p_in)
        u_comp = 0.0
        if mode == "inverse_model":
            d = self.drive
            qw, dqw, ddqw = self._q_omega.update(omega)
            k = d.J / d.K_phi
            if self._command_source:
                u_hat = self._q_command.update(self._u_prev2)[0]
            else:
                qi, dqi, _ = self._q_current.update(current)
                u_hat = armature_voltage(d, qi, dqi, qw)
            u_a0 = armature_voltage(d, k * dqw, k * ddqw, qw)
            u_comp = self.comp_gain * (u_hat - u_a0)
        elif mode == "model_following":
            d = self.drive
            if model_omega is None or model_current is None:
                fallback = True
                u_comp = self._u_comp * self._fade
            else:
                # Eq. 9 and Q are linear, so Q[u_hat_A] - Q[u_A0] is eq. 9 applied to the filtered
                # differences i - i_A0 and omega - omega_0: one filter pass instead of two.
                qi, dqi, _ = self._q_current.update(current - model_current)
                qw, _, _ = self._q_omega.update(omega - model_omega)
                u_comp = self.comp_gain * armature_voltage(d, qi, dqi, qw)
        elif mode == "lugre_feedforward" and self._lugre_on:
            f_hat = self._lugre.update(omega)
            u_comp = self.drive.R_A * f_hat / self.drive.K_phi
        self._u_comp = u_comp
        u = u_ctrl + u_comp
        lim = self.voltage_limit
        saturated = False
        if not math.isfinite(u):
            u, saturated = 0.0, True
        elif u > lim:
            u, saturated = lim, True
        elif u < -lim:
            u, saturated = -lim, True
        self._last_saturation = 0.0 if not saturated else math.copysign(1.0, u)
        self._u_prev2, self._u_prev1 = self._u_prev1, u
        return ControlOutput(u, u_ctrl, u_comp, error, saturated, fallback)

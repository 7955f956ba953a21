"""The no-load reference loop of Fig. 1 (upper half), eqs. 5 and 8.

The same drive with T_load = 0 under the same P / H_R / H_inv controller on the same reference.

Its states (theta_0, omega_0, i_A0) feed the ``model_following`` compensation and the
"deviation from the no-load model" metric. It uses the controller's (nominal) view of the drive
and the same one-period computation delay as the real loop.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

from dc_servo_friction.core.controller import PositionController
from dc_servo_friction.core.drive import DcDrive, DriveSample
from dc_servo_friction.core.params import Config


class ModelStep(NamedTuple):
    """One sample of the no-load loop.

    Attributes:
        state: theta_0 [rad], omega_0 [rad/s], i_A0 [A] at the sample instant.
        voltage: u_A0 [V], the model controller's command computed from this sample.
    """

    state: DriveSample
    voltage: float


class NoLoadLoop:
    """No-load drive + its own controller (mode ``none``), advanced one period per call."""

    def __init__(self, config: Config, kp: float) -> None:
        """Create the loop at rest with P gain kp [V/rad]."""
        self.config = config
        no_friction = replace(config.friction, enabled=False)
        nominal = replace(config.nominal_drive, external_torque=0.0)
        self.plant = DcDrive(nominal, no_friction, config.control.dt_s)
        self.controller = PositionController(config, kp, mode="none")
        self._pending = 0.0

    def reset(self) -> None:
        """Return to rest."""
        self.plant.reset()
        self.controller.reset()
        self._pending = 0.0

    @property
    def pending(self) -> float:
        """u_A0 [V] computed at the last sample, applied over the next period."""
        return self._pending

    def step(self, reference: float) -> ModelStep:
        """Sample, compute u_A0 for this sample, and advance the model plant one period.

        The plant is advanced with the previous command (one period of computation delay), exactly
        like the real drive.
        """
        state = self.plant.sample()
        out = self.controller.step(reference, state.theta, state.omega, state.current)
        self.plant.step(self._pending)
        self._pending = out.voltage
        return ModelStep(state, out.voltage)

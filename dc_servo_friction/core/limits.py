"""Limits found before work starts: a memory budget for recorded arrays and a numerical trial of the models.

Both run at load time (``dc-servo simulate``, ``dc-servo run``), so a configuration that would run out
of memory hours later, or whose models are singular or non-finite (in range field by field, e.g.
``drive.J = 1e3``, ``drive.K_phi = 1e-6``, ``drive.R_A = 1e300``, ``drive.L_A = 1e-300``), is refused
with one line instead of a MemoryError or a traceback.

* :func:`check_memory`: samples x recorded arrays x 8 bytes against :data:`MEMORY_BUDGET_BYTES`.
* :func:`check_numerics`: builds what every run builds from the configuration (the drive's exact
  discretization, the gain schedule with its margins, the controller's filters, the no-load loop)
  and integrates one period from rest at +-voltage_limit; anything that raises or is non-finite is
  a :class:`~dc_servo_friction.core.schema.ConfigError` naming the drive and nominal parameters.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import duration_s
from dc_servo_friction.core.schema import ConfigError

#: Largest memory the recorded per-sample arrays of one process may take [bytes] (2 GiB).
MEMORY_BUDGET_BYTES = 2 * 1024**3


def samples_of(config: Config) -> float:
    """Number of samples of the run (a float: it may be far beyond any integer that fits)."""
    return duration_s(config.reference, config.friction.vs) * config.control.rate_hz + 1.0


def check_memory(config: Config, bytes_per_sample: int, what: str) -> None:
    """Refuse a run whose ``what`` (``bytes_per_sample`` per sample) exceeds the memory budget.

    Raises:
        ConfigError: The estimate exceeds :data:`MEMORY_BUDGET_BYTES`, with the longest duration that fits.
    """
    n = samples_of(config)
    need = n * bytes_per_sample
    if not need <= MEMORY_BUDGET_BYTES:
        longest = MEMORY_BUDGET_BYTES / bytes_per_sample / config.control.rate_hz
        msg = (
            f"reference duration {duration_s(config.reference, config.friction.vs):g} s at "
            f"{config.control.rate_hz:g} Hz needs {need / 1024**3:.3g} GiB for {what} "
            f"(budget {MEMORY_BUDGET_BYTES / 1024**3:g} GiB): at most {longest:.4g} s"
        )
        raise ConfigError(msg)


def _drive_keys(config: Config) -> str:
    d, n = config.drive, config.nominal
    return (
        f"drive.R_A = {d.R_A:g}, drive.L_A = {d.L_A:g}, drive.K_phi = {d.K_phi:g}, drive.J = {d.J:g} "
        f"(nominal factors {n.R_A_factor:g}, {n.L_A_factor:g}, {n.K_phi_factor:g}, {n.J_factor:g})"
    )


def check_numerics(config: Config) -> None:
    """Build the models of a run and integrate one period; refuse what is singular or non-finite.

    Raises:
        ConfigError: One line naming the parameters and what failed.
    """
    from dc_servo_friction.core.controller import PositionController
    from dc_servo_friction.core.drive import DcDrive
    from dc_servo_friction.core.engine import gain_for
    from dc_servo_friction.core.noload import NoLoadLoop

    try:
        with warnings.catch_warnings(), np.errstate(all="raise"):
            warnings.simplefilter("error", RuntimeWarning)
            decision = gain_for(config)
            PositionController.guarded(config, decision)
            NoLoadLoop(config, decision.kp).step(0.0)
            for u in (config.drive.voltage_limit, -config.drive.voltage_limit):
                drive = DcDrive(config.drive, config.friction, config.control.dt_s)
                drive.step(u)
                state = (drive.theta, drive.omega, drive.current, drive.friction_torque)
                if not all(math.isfinite(x) for x in state):
                    msg = f"one period at {u:g} V gives a non-finite state {state!r}"
                    raise FloatingPointError(msg)
    except ConfigError as exc:
        msg = f"{_drive_keys(config)}: {exc}"
        raise ConfigError(msg) from None
    except (ArithmeticError, ValueError, np.linalg.LinAlgError, RuntimeWarning) as exc:
        msg = f"{_drive_keys(config)}: the models are singular or non-finite ({type(exc).__name__}: {exc})"
        raise ConfigError(msg) from None

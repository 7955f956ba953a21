"""Typed, validated parameter sets of the drive, friction, controller, compensation and reference.

Each dataclass is frozen and checks every field against the one schema in
:mod:`dc_servo_friction.core.schema` (range, finiteness) in ``__post_init__``, plus the
cross-field rules the schema cannot express (F_S >= F_C, table shapes). Errors are
:class:`~dc_servo_friction.core.schema.ConfigError` (a ``ValueError``) naming the field, the value
and the allowed range.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import Field, dataclass, field, fields, replace
from typing import Any, ClassVar

from dc_servo_friction.core.schema import SPECS, ConfigError, Value, resolve, validate_value


def _default(key: str) -> Any:
    """Default of a schema key: the dataclasses take their defaults from the one schema."""
    return SPECS[key].default


def _default_tuple(key: str) -> Any:
    """Default of a list-valued schema key as a tuple (frozen dataclasses hold tuples)."""
    return tuple(SPECS[key].default)  # type: ignore[arg-type]


class _SchemaGroup:
    """Base of the parameter groups: ``__post_init__`` checks every field against the schema group.

    A subclass names its schema group in the class statement (``class DriveParams(_SchemaGroup,
    group="drive")``) and overrides :meth:`_check` for the cross-field rules the schema cannot express.
    """

    _group: ClassVar[str]

    def __init_subclass__(cls, *, group: str, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._group = group

    def __post_init__(self) -> None:
        """Validate every field against the schema (normalising lists to tuples), then the cross-field rules."""
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            key = f"{self._group}.{f.name}"
            checked: Any = validate_value(key, list(value) if isinstance(value, tuple) else value)
            object.__setattr__(self, f.name, tuple(checked) if isinstance(value, tuple) else checked)
        self._check()

    def _check(self) -> None:
        """Cross-field rules of the group (none by default); raise ConfigError on a violation."""


@dataclass(frozen=True)
class DriveParams(_SchemaGroup, group="drive"):
    """DC drive of eq. 4. Units: R_A [ohm], L_A [H], K_phi [N*m/A], J [kg*m^2], limits [V], [A]."""

    R_A: float = _default("drive.R_A")
    L_A: float = _default("drive.L_A")
    K_phi: float = _default("drive.K_phi")
    J: float = _default("drive.J")
    voltage_limit: float = _default("drive.voltage_limit")
    current_limit: float = _default("drive.current_limit")
    external_torque: float = _default("drive.external_torque")
    substeps: int = _default("drive.substeps")

    @property
    def Tm(self) -> float:
        """Electromechanical time constant T_m = J R_A / K_phi^2 [s] (eq. 5)."""
        return self.J * self.R_A / self.K_phi**2

    @property
    def Ta(self) -> float:
        """Electrical time constant T_A = L_A / R_A [s] (eq. 5)."""
        return self.L_A / self.R_A

    @property
    def wN(self) -> float:
        """Natural frequency omega_N = 1 / sqrt(T_m T_A) [rad/s] (eq. 8)."""
        return 1.0 / math.sqrt(self.Tm * self.Ta)

    @property
    def xi(self) -> float:
        """Damping ratio of T_m T_A s^2 + T_m s + 1 (eq. 5), used by the inverse of eq. 7."""
        return 0.5 * self.Tm * self.wN


@dataclass(frozen=True)
class FrictionParams(_SchemaGroup, group="friction"):
    """LuGre friction of eqs. 1-3. Units: sigma0 [N*m/rad], sigma1, alpha2 [N*m*s/rad], Fc, Fs [N*m], vs [rad/s]."""

    enabled: bool = _default("friction.enabled")
    sigma0: float = _default("friction.sigma0")
    sigma1: float = _default("friction.sigma1")
    alpha2: float = _default("friction.alpha2")
    Fc: float = _default("friction.Fc")
    Fs: float = _default("friction.Fs")
    vs: float = _default("friction.vs")

    def _check(self) -> None:
        """F_S >= F_C (eq. 3)."""
        if self.Fs < self.Fc:
            msg = f"friction.Fs = {self.Fs!r} is out of range: expected Fs >= friction.Fc = {self.Fc!r} N*m"
            raise ConfigError(msg)


@dataclass(frozen=True)
class NominalParams(_SchemaGroup, group="nominal"):
    """Controller's view of the drive as factors of the true values (model error studies)."""

    R_A_factor: float = _default("nominal.R_A_factor")
    L_A_factor: float = _default("nominal.L_A_factor")
    K_phi_factor: float = _default("nominal.K_phi_factor")
    J_factor: float = _default("nominal.J_factor")

    def apply(self, drive: DriveParams) -> DriveParams:
        """Return the drive as the controller believes it to be."""
        return replace(
            drive,
            R_A=drive.R_A * self.R_A_factor,
            L_A=drive.L_A * self.L_A_factor,
            K_phi=drive.K_phi * self.K_phi_factor,
            J=drive.J * self.J_factor,
        )


@dataclass(frozen=True)
class ControlParams(_SchemaGroup, group="control"):
    """Position controller of eqs. 6, 7, 11. Units: rate_hz [Hz], T_F [s], Kp [V/rad], Kp_xd [V]."""

    rate_hz: float = _default("control.rate_hz")
    T_F: float = _default("control.T_F")
    wc_ratio: float = _default("control.wc_ratio")
    Kp_schedule: str = _default("control.Kp_schedule")
    Kp: float = _default("control.Kp")
    Kp_xd: float = _default("control.Kp_xd")
    Kp_table_xd: tuple[float, ...] = _default_tuple("control.Kp_table_xd")
    Kp_table_gain: tuple[float, ...] = _default_tuple("control.Kp_table_gain")
    stability_policy: str = _default("control.stability_policy")
    min_gain_margin_db: float = _default("control.min_gain_margin_db")
    min_phase_margin_deg: float = _default("control.min_phase_margin_deg")
    plant_error: float = _default("control.plant_error")
    family_min_gain_margin_db: float = _default("control.family_min_gain_margin_db")
    integral_wi: float = _default("control.integral_wi")

    def _check(self) -> None:
        """The look-up table has matching, strictly increasing scales."""
        xd, gain = self.Kp_table_xd, self.Kp_table_gain
        if len(xd) != len(gain):
            msg = f"control.Kp_table_gain has {len(gain)} entries: expected as many as control.Kp_table_xd ({len(xd)})"
            raise ConfigError(msg)
        if any(b <= a for a, b in itertools.pairwise(xd)):
            msg = f"control.Kp_table_xd = {list(xd)!r} is not allowed: expected strictly increasing scales in rad"
            raise ConfigError(msg)

    @property
    def dt_s(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class CompensationParams(_SchemaGroup, group="compensation"):
    """Friction compensation of eqs. 9-10 and the baselines. tau_q [s]; gain, lugre_factor [-]; u_hat_source."""

    mode: str = _default("compensation.mode")
    tau_q: float = _default("compensation.tau_q")
    lead_factor: float = _default("compensation.lead_factor")
    tau_q_model_following: float = _default("compensation.tau_q_model_following")
    u_hat_source: str = _default("compensation.u_hat_source")
    gain: float = _default("compensation.gain")
    lugre_factor: float = _default("compensation.lugre_factor")


@dataclass(frozen=True)
class ReferenceParams(_SchemaGroup, group="reference"):
    """Reference trajectory. amplitude [rad], frequency [Hz] (0 = paper's), duration [s] (0 = periods/f)."""

    name: str = _default("reference.name")
    amplitude: float = _default("reference.amplitude")
    frequency: float = _default("reference.frequency")
    periods: float = _default("reference.periods")
    duration: float = _default("reference.duration")


@dataclass(frozen=True)
class AnalysisParams(_SchemaGroup, group="analysis"):
    """Analysis thresholds. stuck_velocity [rad/s]."""

    stuck_velocity: float = _default("analysis.stuck_velocity")


def _group_class(group_field: Field[Any]) -> type[_SchemaGroup]:
    """The parameter class of one of :class:`Config`'s fields (its ``default_factory``)."""
    factory = group_field.default_factory
    assert isinstance(factory, type) and issubclass(factory, _SchemaGroup), group_field.name
    return factory


@dataclass(frozen=True)
class Config:
    """The whole validated configuration of one experiment."""

    drive: DriveParams = field(default_factory=DriveParams)
    friction: FrictionParams = field(default_factory=FrictionParams)
    nominal: NominalParams = field(default_factory=NominalParams)
    control: ControlParams = field(default_factory=ControlParams)
    compensation: CompensationParams = field(default_factory=CompensationParams)
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    analysis: AnalysisParams = field(default_factory=AnalysisParams)

    @staticmethod
    def from_values(values: Mapping[str, Value] | None = None) -> Config:
        """Build a Config from dotted keys (missing keys take the schema's defaults)."""
        full = resolve(values)
        groups: dict[str, dict[str, object]] = {}
        known = {f.name for f in fields(Config)}
        for key, value in full.items():
            group, _, name = key.partition(".")
            if group in known:  # node-only groups (timing.*, recorder.*) are not part of the experiment
                groups.setdefault(group, {})[name] = tuple(value) if isinstance(value, list) else value
        built: dict[str, Any] = {f.name: _group_class(f)(**groups[f.name]) for f in fields(Config)}
        return Config(**built)

    def with_values(self, changes: Mapping[str, Value]) -> Config:
        """This configuration with some dotted keys changed (validated, as :meth:`from_values` would).

        Only the groups of the changed keys are built again, with their checks: a live parameter set
        costs a fraction of a whole :meth:`from_values`. Node-only keys (``timing.*``) are ignored.
        """
        known = {f.name for f in fields(Config)}
        by_group: dict[str, dict[str, object]] = {}
        for key, value in changes.items():
            group, _, name = key.partition(".")
            if group in known:
                checked = validate_value(key, value)
                by_group.setdefault(group, {})[name] = tuple(checked) if isinstance(checked, list) else checked
        return replace(self, **{g: replace(getattr(self, g), **kw) for g, kw in by_group.items()})

    def to_values(self) -> dict[str, Value]:
        """Return the dotted-key form (the inverse of :meth:`from_values`)."""
        out: dict[str, Value] = {}
        for group_field in fields(self):
            group_name = group_field.name
            group = getattr(self, group_name)
            for f in fields(group):
                value = getattr(group, f.name)
                out[f"{group_name}.{f.name}"] = list(value) if isinstance(value, tuple) else value
        return out

    @property
    def nominal_drive(self) -> DriveParams:
        """The drive as the controller and the no-load model see it."""
        return self.nominal.apply(self.drive)

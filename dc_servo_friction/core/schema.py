"""The one parameter schema: names, types, defaults, units, ranges and descriptions.

Every configurable value of the system is declared here exactly once. The YAML files in
``config/``, the ``--set key=value`` options of the CLI and the ROS parameters of the nodes
all use these dotted keys (``drive.R_A``, ``friction.Fs``, ...), which follow the paper's
symbols. The nodes turn each :class:`ParamSpec` into a ``ParameterDescriptor``; the CLI and the
offline engine call :func:`validate_value` and :func:`load_config_file` directly.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dc_servo_friction.core.names import (
    COMPENSATION_MODES,
    KP_SCHEDULES,
    MULTIPLE_PUBLISHER_POLICIES,
    REFERENCE_NAMES,
    STABILITY_POLICIES,
    STORAGES,
    TIMING_MODES,
    U_HAT_SOURCES,
)

Value = bool | int | float | str | list[float]


class ConfigError(ValueError):
    """A configuration value, key or file is invalid; the message names it and the allowed range."""


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one parameter.

    Attributes:
        key: Dotted name, e.g. ``drive.R_A``.
        default: Default value; its Python type is the parameter's type.
        unit: Physical unit ("" for dimensionless or text).
        description: What the parameter means (paper equation where relevant).
        low: Lower bound or None.
        high: Upper bound or None.
        low_open: True if the lower bound is excluded (``value > low``).
        choices: Allowed values of a text parameter.
        read_only: True where a change mid-run makes no sense (structure, rate, mode).
        required: True if the default (an empty text) must be overridden before a node starts.
    """

    key: str
    default: Value
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False
    required: bool = False

    @property
    def kind(self) -> type:
        """Python type of the value (bool, int, float, str or list)."""
        return type(self.default)

    def range_text(self) -> str:
        """Human-readable allowed range, used in every error message."""
        if self.required:
            return "a non-empty text (required)"
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.kind is bool:
            return "true or false"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if (self.low is None or self.low_open) else "["
        right = ")" if self.high is None else "]"
        what = "finite numbers" if self.kind is not list else "lists of finite numbers"
        return f"{what} in {left}{lo}, {hi}{right}" + (f" {self.unit}" if self.unit else "")


_SIGMA1_DEFAULT = math.sqrt(1.0e3 * 2.0e-4)  # sqrt(sigma0 * J) at the default plant: damping ratio 0.5


SCHEMA: tuple[ParamSpec, ...] = (
    # --- drive (eq. 4): the real DC drive and, through nominal.*, the controller's view of it
    ParamSpec("drive.R_A", 2.0, "ohm", "armature resistance R_A (eq. 4)", low=0.0, low_open=True),
    ParamSpec("drive.L_A", 4.0e-3, "H", "armature inductance L_A (eq. 4)", low=0.0, low_open=True),
    ParamSpec("drive.K_phi", 0.1, "N*m/A", "torque and back-EMF constant K_phi (eq. 4)", low=0.0, low_open=True),
    ParamSpec("drive.J", 2.0e-4, "kg*m^2", "rotor plus load inertia J (eq. 4)", low=0.0, low_open=True),
    ParamSpec("drive.voltage_limit", 24.0, "V", "power stage voltage limit |u_A|", low=0.0, low_open=True),
    ParamSpec("drive.current_limit", 5.0, "A", "current limitation |i_A| (paper, conclusions)", low=0.0, low_open=True),
    ParamSpec("drive.external_torque", 0.0, "N*m", "constant external load torque added to friction"),
    ParamSpec(
        "drive.substeps",
        10,
        "",
        "plant sub-steps per control period (LuGre bristle stiffness)",
        low=1,
        high=1000,
        read_only=True,
    ),
    # --- friction (eqs. 1-3): LuGre model of the real drive
    ParamSpec(
        "friction.enabled",
        True,
        "",
        "LuGre friction on the real drive (false: drive == no-load model; lugre_feedforward then believes none)",
    ),
    ParamSpec("friction.sigma0", 1.0e3, "N*m/rad", "bristle stiffness sigma0 (eqs. 1-2)", low=0.0, low_open=True),
    ParamSpec("friction.sigma1", _SIGMA1_DEFAULT, "N*m*s/rad", "bristle damping sigma1 (eq. 2)", low=0.0),
    ParamSpec("friction.alpha2", 5.0e-4, "N*m*s/rad", "viscous friction alpha2 (eq. 2)", low=0.0),
    ParamSpec("friction.Fc", 0.02, "N*m", "Coulomb friction torque F_C (eq. 3)", low=0.0, low_open=True),
    ParamSpec("friction.Fs", 0.03, "N*m", "static friction torque F_S >= F_C (eq. 3)", low=0.0, low_open=True),
    ParamSpec("friction.vs", 0.1, "rad/s", "Stribeck velocity v_s (eq. 3; paper: 0.1 rad/s)", low=0.0, low_open=True),
    # --- nominal: the controller's and no-load model's view of the drive, as factors of drive.*
    ParamSpec("nominal.R_A_factor", 1.0, "", "controller's R_A = factor * drive.R_A", low=0.0, low_open=True),
    ParamSpec("nominal.L_A_factor", 1.0, "", "controller's L_A = factor * drive.L_A", low=0.0, low_open=True),
    ParamSpec("nominal.K_phi_factor", 1.0, "", "controller's K_phi = factor * drive.K_phi", low=0.0, low_open=True),
    ParamSpec("nominal.J_factor", 1.0, "", "controller's J = factor * drive.J", low=0.0, low_open=True),
    # --- control (eqs. 6, 7, 11)
    ParamSpec("control.rate_hz", 1000.0, "Hz", "control and sampling rate", low=1.0, high=100000.0, read_only=True),
    ParamSpec("control.T_F", 1.0e-3, "s", "time constant T_F of the filter H_R (eq. 6)", low=0.0, low_open=True),
    ParamSpec("control.wc_ratio", 3.0, "", "omega_c / omega_N of the causal inverse (eq. 7)", low=1.0, high=100.0),
    ParamSpec(
        "control.Kp_schedule",
        "paper",
        "",
        "P gain source: paper (Kp*x_d = Kp_xd, eq. 11), table (log-log look-up), fixed (control.Kp)",
        choices=KP_SCHEDULES,
    ),
    ParamSpec("control.Kp", 10.0, "V/rad", "fixed P gain (Kp_schedule = fixed)", low=0.0, low_open=True),
    ParamSpec("control.Kp_xd", 1.0, "V", "product Kp * x_d of eq. 11 (paper: 0.1 to 1)", low=0.0, low_open=True),
    ParamSpec(
        "control.Kp_table_xd", [1.0e-4, 1.0], "rad", "look-up table: reference scales x_d", low=0.0, low_open=True
    ),
    ParamSpec(
        "control.Kp_table_gain", [16.0, 1.0], "V/rad", "look-up table: P gains at those scales", low=0.0, low_open=True
    ),
    ParamSpec(
        "control.stability_policy",
        "clamp",
        "",
        "scheduled gain beyond the margins: clamp it to the limit or refuse to start",
        choices=STABILITY_POLICIES,
    ),
    ParamSpec("control.min_gain_margin_db", 6.0, "dB", "required gain margin of the no-load loop", low=0.0, high=60.0),
    ParamSpec(
        "control.min_phase_margin_deg", 30.0, "deg", "required phase margin of the no-load loop", low=0.0, high=90.0
    ),
    ParamSpec(
        "control.integral_wi", 10.0, "rad/s", "integral corner omega_i of the PI baseline", low=0.0, low_open=True
    ),
    # --- compensation (eqs. 9-10) and baselines
    ParamSpec(
        "compensation.mode",
        "inverse_model",
        "",
        "friction compensation: none, inverse_model, model_following (eqs. 9-10); "
        "baselines integral, lugre_feedforward",
        choices=COMPENSATION_MODES,
    ),
    ParamSpec(
        "compensation.tau_q",
        5.0e-4,
        "s",
        "inverse_model: time constant of the Q filter 1/(tau_q s + 1)^2 on measured signals",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "compensation.tau_q_model_following",
        5.0e-2,
        "s",
        "model_following: Q filter time constant; it sets the loop's integral action 1/(2 tau) on theta_0 - theta",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "compensation.u_hat_source",
        "command",
        "",
        "inverse_model: u_hat_A from eq. 9 on the measured current (the paper) "
        "or the voltage commanded over the last period",
        choices=U_HAT_SOURCES,
    ),
    ParamSpec("compensation.gain", 1.0, "", "factor on u_comp (1 = the paper's eq. 10)", low=0.0, high=2.0),
    ParamSpec(
        "compensation.lugre_factor",
        1.0,
        "",
        "lugre_feedforward: model's Fc, Fs, alpha2 = factor * plant's",
        low=0.0,
        low_open=True,
    ),
    # --- reference trajectory
    ParamSpec(
        "reference.name",
        "paper",
        "",
        "trajectory: paper (Figs. 2-3 worst case), sine, trapezoid, steps",
        choices=REFERENCE_NAMES,
    ),
    ParamSpec("reference.amplitude", 1.0e-2, "rad", "amplitude A (paper: 1e-2 rad)", low=0.0, low_open=True),
    ParamSpec("reference.frequency", 0.0, "Hz", "frequency; 0 = the paper's vs / (10 * 2 pi * 1e-2 rad)", low=0.0),
    ParamSpec("reference.periods", 2.0, "", "number of periods", low=0.0, low_open=True),
    ParamSpec("reference.duration", 0.0, "s", "run length; 0 = periods / frequency", low=0.0),
    # --- analysis thresholds
    ParamSpec(
        "analysis.stuck_velocity",
        1.0e-4,
        "rad/s",
        "|omega| below this while the reference moves counts as stuck",
        low=0.0,
        low_open=True,
    ),
)

# --- timing: node-only parameters of the ROS nodes (not part of Config; see nodes/ and core/timing.py)
SCHEMA += (
    ParamSpec(
        "timing.mode",
        "realtime",
        "",
        "realtime: fixed-rate wall-clock loops; lockstep: the drive advances only when the command arrived",
        choices=TIMING_MODES,
        read_only=True,
    ),
    ParamSpec(
        "timing.command_timeout",
        0.05,
        "s",
        "realtime: a newest command older than this makes the drive apply 0 V (safe state)",
        low=0.0,
        high=10.0,
        low_open=True,
    ),
    ParamSpec(
        "timing.drive_state_subscribers",
        1,
        "",
        "drive: matched drive/state subscriptions to wait for before sample 0",
        low=0,
        high=64,
        read_only=True,
    ),
    ParamSpec(
        "timing.wait_subscribers",
        0,
        "",
        "every node that publishes data: matched subscriptions each data topic needs before the node joins the "
        "loop (1: a recorder)",
        low=0,
        high=64,
        read_only=True,
    ),
    ParamSpec(
        "timing.model_lead",
        2,
        "",
        "model: samples the no-load loop publishes ahead of the newest drive sample",
        low=1,
        high=1000,
        read_only=True,
    ),
    ParamSpec(
        "timing.follower_max_lag",
        100,
        "",
        "realtime model and reference: samples they may fall behind the newest drive sample; older ones are "
        "skipped unpublished and counted (skipped_samples), so an overloaded follower sheds load",
        low=1,
        high=1000000,
        read_only=True,
    ),
    ParamSpec(
        "timing.rt_priority",
        0,
        "",
        "SCHED_FIFO priority of every thread of the node (0: ordinary scheduling; needs CAP_SYS_NICE)",
        low=0,
        high=99,
        read_only=True,
    ),
    ParamSpec(
        "timing.phase",
        0.5,
        "",
        "realtime model and reference: publish this fraction of a period after the drive's sample (off the "
        "loop's critical path)",
        low=0.0,
        high=0.9,
        read_only=True,
    ),
    ParamSpec(
        "timing.model_timeout",
        1.0,
        "s",
        "controller, lockstep + model_following: wall time to wait for model/state before passing None",
        low=0.0,
        high=60.0,
        low_open=True,
    ),
    ParamSpec(
        "timing.busy_wait",
        5.0e-5,
        "s",
        "realtime drive: spin without sleeping for this long before each deadline",
        low=0.0,
        high=1.0e-2,
    ),
    ParamSpec(
        "timing.stamp_tolerance",
        1.0,
        "s",
        "inputs: a stamp more than this ahead of the newest accepted one is dropped as far future",
        low=0.0,
        high=3600.0,
        low_open=True,
    ),
    ParamSpec(
        "timing.clock_divider",
        10,
        "",
        "lockstep drive: publish /clock every N samples",
        low=1,
        high=100000,
        read_only=True,
    ),
    ParamSpec(
        "timing.multiple_publishers",
        "safe_state",
        "",
        "drive: while drive/command has more than one publisher, apply 0 V (safe_state) or the first command "
        "per sample",
        choices=MULTIPLE_PUBLISHER_POLICIES,
    ),
    ParamSpec("timing.peer_log_period", 2.0, "s", "log what a node waits for this often", low=0.1, high=3600.0),
    ParamSpec("timing.diagnostics_period", 1.0, "s", "period of the diagnostics topic", low=0.1, high=3600.0),
    ParamSpec(
        "timing.stop_timeout",
        4.0,
        "s",
        "every node: longest shutdown after SIGINT/SIGTERM (the recorder: after its bag is closed); "
        "past it the node prints the stacks of its threads and exits 1",
        low=0.0,
        high=3600.0,
        low_open=True,
        read_only=True,
    ),
    ParamSpec(
        "timing.lockstep_peers",
        "controller model reference recorder",
        "",
        "lockstep drive: the nodes (space-separated names, in the drive's namespace) whose drive/state "
        "subscription it waits for before sample 0",
        read_only=True,
    ),
    ParamSpec(
        "timing.start_timeout",
        120.0,
        "s",
        "drive: give up (exit 1, naming the missing peers) when they are not all up after this long",
        low=0.0,
        high=86400.0,
        low_open=True,
        read_only=True,
    ),
    ParamSpec(
        "timing.settle",
        0.2,
        "s",
        "drive: discovery settling time after all peers matched",
        low=0.0,
        high=60.0,
        read_only=True,
    ),
    ParamSpec(
        "timing.exit_when_done",
        True,
        "",
        "reference: exit 0 after the last sample ('reference done')",
        read_only=True,
    ),
)

# --- recorder: node-only parameters of the recorder node (nodes/recorder.py)
SCHEMA += (
    ParamSpec(
        "recorder.output",
        "",
        "",
        "bag directory to create; an existing path is refused",
        read_only=True,
        required=True,
    ),
    ParamSpec("recorder.storage", "mcap", "", "bag storage plugin", choices=STORAGES, read_only=True),
    ParamSpec(
        "recorder.flush_period",
        0.1,
        "s",
        "the writer flushes the bag this often (MCAP: closes the chunk; sqlite3: commits); bounds what a SIGKILL loses",
        low=0.001,
        high=60.0,
        read_only=True,
    ),
    ParamSpec(
        "recorder.queue_size",
        200_000,
        "messages",
        "bound of the queue between the callbacks and the writer thread; messages that find it full are "
        "dropped and counted",
        low=100,
        high=100_000_000,
        read_only=True,
    ),
    ParamSpec(
        "recorder.discovery_period",
        1.0,
        "s",
        "how often the graph is polled for new nodes (their parameters go into the bag's custom_data)",
        low=0.1,
        high=60.0,
        read_only=True,
    ),
)

SPECS: dict[str, ParamSpec] = {spec.key: spec for spec in SCHEMA}

#: Groups of the experiment (:class:`~dc_servo_friction.core.params.Config`); the others are node-only.
NODE_ONLY_GROUPS: frozenset[str] = frozenset({"timing", "recorder"})


def _select(*patterns: str) -> tuple[str, ...]:
    """Schema keys (in schema order) matching ``group.*`` or naming a key exactly."""
    for pattern in patterns:
        if not pattern.endswith(".*") and pattern not in SPECS:
            msg = f"node key set names {pattern!r}, which is not a schema key"
            raise ValueError(msg)
    return tuple(
        spec.key
        for spec in SCHEMA
        if any(spec.key == p or (p.endswith(".*") and spec.key.startswith(p[:-1])) for p in patterns)
    )


# Timing keys every node uses (ServoNode: diagnostics, shutdown watchdog, scheduling) and those of the
# nodes that publish data and wait for their peers.
_EVERY_NODE = ("timing.mode", "timing.rt_priority", "timing.diagnostics_period", "timing.stop_timeout")
_LOOP_NODE = (*_EVERY_NODE, "timing.wait_subscribers", "timing.peer_log_period")
# The controller's core (PositionController, gain_for) and the model's (NoLoadLoop with the same
# controller) read the whole experiment except the analysis thresholds.
_CONTROL_LOOP = ("drive.*", "friction.*", "nominal.*", "control.*", "compensation.*", "reference.*")

#: The parameters each node declares, in schema order: the one definition used by the nodes'
#: declarations, the params files (`dc-servo run`, ``config/dc_servo.yaml``) and the tests.
NODE_KEYS: dict[str, tuple[str, ...]] = {
    # The plant (DcDrive of drive.*, friction.*) at the sample rate; no controller gain.
    "drive": _select(
        "drive.*",
        "friction.*",
        "control.rate_hz",
        *_LOOP_NODE,
        "timing.command_timeout",
        "timing.drive_state_subscribers",
        "timing.lockstep_peers",
        "timing.start_timeout",
        "timing.busy_wait",
        "timing.clock_divider",
        "timing.multiple_publishers",
        "timing.settle",
    ),
    "controller": _select(
        *_CONTROL_LOOP, *_LOOP_NODE, "timing.command_timeout", "timing.stamp_tolerance", "timing.model_timeout"
    ),
    "model": _select(
        *_CONTROL_LOOP,
        *_LOOP_NODE,
        "timing.stamp_tolerance",
        "timing.model_lead",
        "timing.phase",
        "timing.follower_max_lag",
    ),
    # core.reference.sample(reference.*, friction.vs, control.dt_s)
    "reference": _select(
        "reference.*",
        "friction.vs",
        "control.rate_hz",
        *_LOOP_NODE,
        "timing.stamp_tolerance",
        "timing.phase",
        "timing.follower_max_lag",
        "timing.exit_when_done",
    ),
    # The whole experiment goes into the bag's custom_data.
    "recorder": _select(
        *(f"{g}.*" for g in dict.fromkeys(k.partition(".")[0] for k in SPECS) if g not in NODE_ONLY_GROUPS),
        *_EVERY_NODE,
        "recorder.*",
    ),
}


def group_values(values: Mapping[str, Value], group: str) -> dict[str, Value]:
    """Every key of ``group`` by its name in the group (``timing.mode`` -> ``mode``), for a typed struct.

    Values come from ``values`` (validated) or, where missing, the schema default.

    Raises:
        ConfigError: A value is out of its range.
    """
    prefix = f"{group}."
    return {
        spec.key.removeprefix(prefix): validate_value(spec.key, values.get(spec.key, spec.default))
        for spec in SCHEMA
        if spec.key.startswith(prefix)
    }


def keys_for_node(name: str) -> tuple[str, ...]:
    """The parameter keys node ``name`` declares (schema order).

    Raises:
        ConfigError: ``name`` is not a node of the system.
    """
    try:
        return NODE_KEYS[name]
    except KeyError:
        msg = f"unknown node {name!r}: expected one of {', '.join(NODE_KEYS)}"
        raise ConfigError(msg) from None


def nodes_of(key: str) -> tuple[str, ...]:
    """The nodes that declare ``key``."""
    return tuple(node for node, keys in NODE_KEYS.items() if key in keys)


def node_only_keys(name: str) -> tuple[str, ...]:
    """The node-only keys (timing.*, recorder.*) that node ``name`` alone declares, for its params-file section.

    A required key is left out: in a node's own section its empty default would win over a
    ``-p key:=value`` given on the command line (ROS applies node sections after ``/**``).
    """
    return tuple(
        k
        for k in keys_for_node(name)
        if k.partition(".")[0] in NODE_ONLY_GROUPS and nodes_of(k) == (name,) and not SPECS[k].required
    )


def defaults() -> dict[str, Value]:
    """Return a fresh dict of every key's default value."""
    return {spec.key: (list(spec.default) if isinstance(spec.default, list) else spec.default) for spec in SCHEMA}


def suggest(key: str, known: Iterable[str] | None = None) -> str:
    """Return ' (did you mean X?)' for the nearest known key, or ''."""
    names = list(SPECS) if known is None else list(known)
    match = difflib.get_close_matches(key, names, n=1, cutoff=0.5)
    return f" (did you mean {match[0]}?)" if match else ""


def spec_for(key: str) -> ParamSpec:
    """Look up a key; an unknown key raises ConfigError naming it and the nearest valid key."""
    try:
        return SPECS[key]
    except KeyError:
        msg = f"unknown parameter {key!r}{suggest(key)}"
        raise ConfigError(msg) from None


def _to_float(spec: ParamSpec, value: float) -> float:
    """float(value), with an integer too large for a float refused as out of range."""
    try:
        return float(value)
    except OverflowError:
        msg = f"{spec.key} = {value!r} is out of range: expected {spec.range_text()}"
        raise ConfigError(msg) from None


def _check_number(spec: ParamSpec, value: float) -> None:
    if not math.isfinite(value):
        msg = f"{spec.key} = {value!r} is not allowed: expected {spec.range_text()}"
        raise ConfigError(msg)
    below = spec.low is not None and (value <= spec.low if spec.low_open else value < spec.low)
    above = spec.high is not None and value > spec.high
    if below or above:
        msg = f"{spec.key} = {value!r} is out of range: expected {spec.range_text()}"
        raise ConfigError(msg)


def validate_value(key: str, value: Any) -> Value:
    """Check one value against its spec and return it in the parameter's type.

    Strings are parsed (``"2.5"``, ``"false"``, ``"[1, 2]"``) so CLI text and YAML values share
    this path. Raises ConfigError naming the key, the value and the allowed range.
    """
    spec = spec_for(key)
    kind = spec.kind
    bad = f"{key} = {value!r} has the wrong type: expected {spec.range_text()}"
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.strip().lower() in ("true", "1", "yes")
        raise ConfigError(bad)
    if kind is str:
        if not isinstance(value, str) or (spec.choices and value not in spec.choices):
            msg = f"{key} = {value!r} is not allowed: expected {spec.range_text()}{suggest(str(value), spec.choices)}"
            raise ConfigError(msg)
        return value
    if kind is list:
        if isinstance(value, str):
            text = value.strip().strip("[]")
            try:
                value = [float(part) for part in text.split(",") if part.strip()]
            except ValueError:
                raise ConfigError(bad) from None
        if not isinstance(value, (list, tuple)) or not value or isinstance(value, str):
            raise ConfigError(bad)
        out: list[float] = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise ConfigError(bad)
            item_value = _to_float(spec, item)
            _check_number(spec, item_value)
            out.append(item_value)
        return out
    # int or float
    number: float
    if isinstance(value, bool):
        raise ConfigError(bad)
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            raise ConfigError(bad) from None
    elif isinstance(value, (int, float)):
        number = _to_float(spec, value)
    else:
        raise ConfigError(bad)
    _check_number(spec, number)
    if kind is int:
        if number != int(number):
            raise ConfigError(bad)
        return int(number)
    return number


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested mappings into dotted keys (``{'drive': {'R_A': 2}}`` -> ``{'drive.R_A': 2}``)."""
    flat: dict[str, Any] = {}
    for name, item in tree.items():
        key = f"{prefix}{name}"
        if isinstance(item, Mapping):
            flat.update(flatten(item, key + "."))
        else:
            flat[key] = item
    return flat


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys to nested mappings (``{'drive.R_A': 2}`` -> ``{'drive': {'R_A': 2}}``): :func:`flatten` undone."""
    tree: dict[str, Any] = {}
    for key, value in values.items():
        node = tree
        *groups, leaf = key.split(".")
        for g in groups:
            node = node.setdefault(g, {})
        node[leaf] = value
    return tree


def _extract_ros_parameters(data: Mapping[str, Any], node_name: str | None) -> dict[str, Any]:
    """Merge ``/**`` and per-node ``ros__parameters`` sections of a ROS parameter file."""
    merged: dict[str, Any] = {}
    sections = ["/**"] + ([node_name, "/" + node_name] if node_name else [])
    for section in sections:
        body = data.get(section)
        if isinstance(body, Mapping) and isinstance(body.get("ros__parameters"), Mapping):
            merged.update(flatten(body["ros__parameters"]))
    return merged


def _refuse_node_sections(file: Path, data: Mapping[str, Any]) -> None:
    """Raise ConfigError naming the first per-node section of ``data`` that holds schema keys."""
    for section, body in data.items():
        if section == "/**" or not isinstance(body, Mapping):
            continue
        keys = [k for k in flatten(body.get("ros__parameters") or {}) if k in SPECS]
        if keys:
            msg = (
                f"{file}: section {section!r} sets {', '.join(keys)} for one node only; this command applies one "
                "set of values to every node: move them under '/**' (each node uses only the keys it declares)"
            )
            raise ConfigError(msg)


def load_config_file(
    path: str | Path, node_name: str | None = None, *, refuse_node_sections: bool = False
) -> dict[str, Value]:
    """Read a YAML file in ROS parameter-file form (or plain nested form) and validate it.

    Only keys of the schema are returned. Per-node sections other than ``/**`` may hold node-only
    parameters (timing, recorder output); those are ignored here unless ``node_name`` selects
    them, in which case their unknown keys are left for the node to check. With
    ``refuse_node_sections`` a per-node section holding schema keys is refused instead (a reader
    that applies one set of values to every node would otherwise drop them silently).

    Raises:
        ConfigError: missing or unreadable file, invalid YAML, unknown key, bad value. The
            message names the file, the key, the value and the allowed range.
    """
    import yaml  # local: only file loading needs PyYAML

    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        msg = f"{file}: cannot read config file: {exc.strerror or exc}"
        raise ConfigError(msg) from None
    from dc_servo_friction.core.yamlstrict import StrictYamlError, load

    try:
        data = load(text)
    except StrictYamlError as exc:
        msg = f"{file}: {exc}"
        raise ConfigError(msg) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        msg = f"{file}: invalid YAML{where}: {getattr(exc, 'problem', exc)}"
        raise ConfigError(msg) from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        msg = f"{file}: expected a mapping of parameters at the top level"
        raise ConfigError(msg)
    is_ros = any(isinstance(v, Mapping) and "ros__parameters" in v for v in data.values())
    if is_ros:
        if refuse_node_sections:
            _refuse_node_sections(file, data)
        shared = _extract_ros_parameters({"/**": data.get("/**", {})}, None)
        node_only = _extract_ros_parameters(data, node_name) if node_name else {}
        raw = {**shared, **{k: v for k, v in node_only.items() if k in SPECS}}
    else:
        raw = flatten(data)
    out: dict[str, Value] = {}
    for key, value in raw.items():
        try:
            out[key] = validate_value(key, value)
        except ConfigError as exc:
            msg = f"{file}: {exc}"
            raise ConfigError(msg) from None
    return out


def parse_set(items: Iterable[str]) -> dict[str, Value]:
    """Parse ``key=value`` strings from ``--set`` into validated values."""
    out: dict[str, Value] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            msg = f"--set {item!r}: expected key=value"
            raise ConfigError(msg)
        key = key.strip()
        out[key] = validate_value(key, text.strip())
    return out


def resolve(overrides: Mapping[str, Value] | None = None) -> dict[str, Value]:
    """Return the defaults updated with validated overrides."""
    values = defaults()
    for key, value in (overrides or {}).items():
        values[key] = validate_value(key, value)
    return values

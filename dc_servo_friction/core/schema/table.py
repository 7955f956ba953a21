"""The schema table: every parameter of the system, declared once, and the look-ups on it.

Part of :mod:`dc_servo_friction.core.schema`; import the names from there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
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
from dc_servo_friction.core.schema.spec import ConfigError, ParamSpec, Value, check_value, nearest

# The paper's reference frequency, stated rather than derived from friction.vs (so a change of the plant's
# friction does not move the reference): vs / (10 * 2 pi * 1e-2 rad) at the paper's vs = 0.1 rad/s, i.e. a
# peak reference velocity of vs / 10 at 1e-2 rad, where the velocity reverses in the Stribeck regime.
_PAPER_FREQUENCY_HZ = 1.0 / (2.0 * math.pi)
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
    ParamSpec(
        "control.wc_ratio",
        12.0,
        "",
        "omega_c / omega_N of the causal inverse (eq. 7); a faster omega_c lets the margins allow a larger Kp",
        low=1.0,
        high=100.0,
    ),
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
        "control.plant_error",
        0.2,
        "",
        "whole-loop check: relative error of the plant family on R_A, L_A, K_phi and J (0.2: every +-20 % corner)",
        low=0.0,
        high=0.9,
    ),
    ParamSpec(
        "control.family_min_gain_margin_db",
        1.0,
        "dB",
        "whole-loop check: gain margin the presliding regime and every plant of the family must keep (and be stable)",
        low=0.0,
        high=60.0,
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
        2.2e-3,
        "s",
        "inverse_model: time constant of the Q filter 1/(tau_q s + 1)^2 on measured signals",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "compensation.lead_factor",
        1.0,
        "",
        "inverse_model: lead a = lead_factor * 2 tau_q on the estimate, u_comp = (1 + a (1 - z^-1) / dt) "
        "(Q[u_hat_A] - Q[u_A0]); 1 cancels the Q filter's first-order lag 2 tau_q, 0 is the paper's eq. 10",
        low=0.0,
        high=4.0,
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
    ParamSpec(
        "reference.frequency",
        _PAPER_FREQUENCY_HZ,
        "Hz",
        "frequency (paper: 1/(2 pi) Hz, peak velocity vs/10 at 1e-2 rad); 0 = derive from friction.vs as "
        "vs / (10 * 2 pi * 1e-2 rad)",
        low=0.0,
    ),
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
        "timing.min_in_time",
        0.5,
        "1",
        "realtime drive: below this share of the last second's commands in time it applies 0 V (DEGRADED: held late "
        "commands act as extra delay) until the share is 0.05 above it again; 0: never",
        low=0.0,
        high=1.0,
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
        "lockstep: the nodes of the run besides the drive (space-separated names, in one namespace); the "
        "drive waits for their drive/state subscription before sample 0, and with the recorder among them "
        "every node waits for the recorder to subscribe to its data topics",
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


def defaults() -> dict[str, Value]:
    """Return a fresh dict of every key's default value."""
    return {spec.key: (list(spec.default) if isinstance(spec.default, list) else spec.default) for spec in SCHEMA}


def suggest(key: str, known: Iterable[str] | None = None) -> str:
    """Return ' (did you mean X?)' for the nearest known key (default: every schema key), or ''."""
    return nearest(key, SPECS if known is None else known)


def spec_for(key: str) -> ParamSpec:
    """Look up a key; an unknown key raises ConfigError naming it and the nearest valid key."""
    try:
        return SPECS[key]
    except KeyError:
        msg = f"unknown parameter {key!r}{suggest(key)}"
        raise ConfigError(msg) from None


def validate_value(key: str, value: Any) -> Value:
    """Check ``value`` against the spec of ``key`` (:func:`check_value`); return it in the parameter's type.

    Raises:
        ConfigError: An unknown key (with the nearest one) or a bad value (naming the allowed range).
    """
    return check_value(spec_for(key), value)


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


def resolve(overrides: Mapping[str, Value] | None = None) -> dict[str, Value]:
    """Return the defaults updated with validated overrides."""
    values = defaults()
    for key, value in (overrides or {}).items():
        values[key] = validate_value(key, value)
    return values

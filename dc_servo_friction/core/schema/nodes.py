"""The parameters each node declares (:data:`NODE_KEYS`), drawn from the schema table.

Part of :mod:`dc_servo_friction.core.schema`; import the names from there.
"""

from __future__ import annotations

from dc_servo_friction.core.schema.spec import ConfigError
from dc_servo_friction.core.schema.table import NODE_ONLY_GROUPS, SCHEMA, SPECS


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
_LOOP_NODE = (*_EVERY_NODE, "timing.wait_subscribers", "timing.peer_log_period", "timing.lockstep_peers")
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
        "timing.min_in_time",
        "timing.drive_state_subscribers",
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


#: The node that owns the keys another node shares with it: a runtime set goes to the owner, and the
#: other node takes the owner's values (nodes.owner). The model's no-load loop is the controller's
#: loop without load, so the controller owns every experiment key the model uses.
OWNERS: dict[str, str] = {"model": "controller"}


def owned_keys(name: str) -> tuple[str, tuple[str, ...]] | None:
    """The owner of node ``name``'s shared keys and those keys (schema order), or None if it owns its keys.

    Shared: the experiment keys (not ``timing.*``, ``recorder.*``) that both nodes declare.
    """
    owner = OWNERS.get(name)
    if owner is None:
        return None
    theirs = set(keys_for_node(owner))
    return owner, tuple(k for k in keys_for_node(name) if k in theirs and k.partition(".")[0] not in NODE_ONLY_GROUPS)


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

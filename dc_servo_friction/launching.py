"""What ``ros2 launch dc_servo_friction dc_servo.launch.py`` starts, as plain data (no ``launch`` import).

``launch/dc_servo.launch.py`` turns each :class:`NodeLaunch` of :func:`launch_plan` into a
``launch_ros`` Node. Keeping the choice here makes it testable where the ``launch`` package is not
installed, and keeps the launch file a thin adapter.

Every node gets the params file first and then its overrides of the plan: launch_ros writes a
parameter dict as a second params file under ``/**``, which wins over the first file's ``/**``
entries (rcl merges later files into earlier ones). The run ends when the reference node exits
after its last sample (:attr:`NodeLaunch.ends_run`): the launch then stops every node at once with
SIGINT, which the nodes survive (see :mod:`dc_servo_friction.nodes`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from dc_servo_friction.core.names import COMPOSABLE_NODES, CONTAINER_NAME, LAYOUTS, NODE_NAMES, STORAGES
from dc_servo_friction.core.schema import SPECS, ConfigError, Value, load_config_file, validate_value

#: The ROS package (ament index name) of the executables and of the shipped params file.
PACKAGE = "dc_servo_friction"
#: Parameters of the recorder that name its bag and storage (recorder-only, not schema keys).
RECORDER_OUTPUT = "recorder.output"
RECORDER_STORAGE = "recorder.storage"


@dataclass(frozen=True)
class LaunchArgument:
    """One argument of the launch file.

    Attributes:
        name: Argument name (``ros2 launch ... name:=value``).
        default: Default value ("" means: what the params file says).
        description: Shown by ``ros2 launch --show-args``.
    """

    name: str
    default: str
    description: str


#: The launch file's arguments, in the order ``--show-args`` lists them.
LAUNCH_ARGUMENTS: tuple[LaunchArgument, ...] = (
    LaunchArgument("timing", "", "timing.mode: realtime or lockstep (default: the params file's)"),
    LaunchArgument("compensation", "", "compensation.mode (default: the params file's)"),
    LaunchArgument("namespace", "", "namespace of every node, e.g. /axis1 (topics are relative)"),
    LaunchArgument("params_file", "", "ROS params file (default: the installed config/dc_servo.yaml)"),
    LaunchArgument("bag", "", "bag directory the recorder creates; empty: no recorder"),
    LaunchArgument("storage", STORAGES[0], "bag storage: " + ", ".join(STORAGES)),
    LaunchArgument(
        "layout",
        "processes",
        "processes: one process per node; composed: the loop nodes in one process (the container servo)",
    ),
)


@dataclass(frozen=True)
class NodeLaunch:
    """One node the launch file starts.

    Attributes:
        executable: Executable (and node name) in :data:`PACKAGE`.
        parameters: Overrides applied after the params file.
        ends_run: The launch shuts down when this node exits (the reference, after its last sample).
        hosted: The container's nodes and each one's overrides (then ``parameters`` is empty, the process
            takes no node name and its arguments are :meth:`arguments`).
    """

    executable: str
    parameters: dict[str, Value] = field(default_factory=dict)
    ends_run: bool = False
    hosted: dict[str, dict[str, Value]] = field(default_factory=dict)

    def arguments(self) -> list[str]:
        """The executable's own arguments (the container's ``--nodes``)."""
        return ["--nodes", ",".join(self.hosted)] if self.hosted else []

    def params_document(self) -> dict[str, object]:
        """The hosted nodes' overrides as a params-file document (one section per node)."""
        return {name: {"ros__parameters": dict(params)} for name, params in self.hosted.items()}


def lockstep_peers(started: Iterable[str]) -> str:
    """``timing.lockstep_peers`` for a run of the ``started`` nodes: every one of them but the drive."""
    return " ".join(n for n in started if n != "drive")


def launch_plan(
    params_file: str | Path,
    timing: str = "",
    compensation: str = "",
    bag: str = "",
    storage: str = STORAGES[0],
    *,
    layout: str = "processes",
) -> list[NodeLaunch]:
    """The nodes to start for the launch arguments ("" keeps the params file's value).

    The params file is read (and validated) here too: its ``timing.mode`` decides ``use_sim_time``
    when the ``timing`` argument is empty. ``layout = composed`` puts the loop nodes, with the same
    overrides each, into one container entry (the recorder keeps its own).

    Raises:
        ConfigError: The params file or an argument is invalid; the message names it.
    """
    from_file = load_config_file(params_file)
    common: dict[str, Value] = {}
    if timing:
        common["timing.mode"] = validate_value("timing.mode", timing)
    if compensation:
        common["compensation.mode"] = validate_value("compensation.mode", compensation)
    if storage not in STORAGES:
        msg = f"storage = {storage!r} is not allowed: expected one of {', '.join(STORAGES)}"
        raise ConfigError(msg)
    if layout not in LAYOUTS:
        msg = f"layout = {layout!r} is not allowed: expected one of {', '.join(LAYOUTS)}"
        raise ConfigError(msg)
    mode = timing or str(from_file.get("timing.mode", SPECS["timing.mode"].default))
    names = [n for n in NODE_NAMES if bag or n != "recorder"]
    plan = []
    for name in names:
        params = dict(common)
        if name == "recorder":
            params[RECORDER_OUTPUT] = bag
            params[RECORDER_STORAGE] = storage
        if mode == "lockstep" and name != "drive":
            params["use_sim_time"] = True  # the drive publishes the simulation time on /clock
        if name != "recorder":
            params["timing.lockstep_peers"] = lockstep_peers(names)
        plan.append(NodeLaunch(name, params, ends_run=name == "reference"))
    if layout == "processes":
        return plan
    hosted = {n.executable: n.parameters for n in plan if n.executable in COMPOSABLE_NODES}
    hosted = {name: hosted[name] for name in COMPOSABLE_NODES}
    return [*(n for n in plan if n.executable not in hosted), NodeLaunch(CONTAINER_NAME, ends_run=True, hosted=hosted)]

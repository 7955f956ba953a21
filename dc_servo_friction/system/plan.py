"""The node plan of a run: which nodes, their parameters file, their command lines, their stop order.

Pure data and text, no process is started here and rclpy is not imported. :func:`plan_nodes` turns a
set of schema values, a timing mode and a subset of the five nodes into a :class:`NodePlan`: one ROS
params-file document (every schema value under ``/**``, node-only values per node) plus the
per-node settings that follow from which nodes run together (how many ``drive/state`` readers the
drive waits for, the recorder's bag, ``use_sim_time`` in lock-step, SCHED_FIFO priorities).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dc_servo_friction.core.names import NODE_NAMES, STORAGES, TIMING_MODES
from dc_servo_friction.core.schema import SCHEMA, Value, nest, validate_value
from dc_servo_friction.launching import lockstep_peers

#: The nodes on the loop's critical path (drive -> controller -> drive).
CRITICAL_NODES: tuple[str, ...] = ("drive", "controller")
#: Spawn order of :data:`~dc_servo_friction.core.names.NODE_NAMES`: the recorder first (it subscribes to
#: everything), the drive last (it waits anyway).
NODES: tuple[str, ...] = tuple(sorted(NODE_NAMES, key=lambda n: (n == "drive", n != "recorder")))
#: Stop order after the run: the critical path first, the recorder last.
STOP_ORDER: tuple[str, ...] = (
    *CRITICAL_NODES,
    *(n for n in NODE_NAMES if n not in {*CRITICAL_NODES, "recorder"}),
    "recorder",
)
#: The nodes that subscribe to ``drive/state`` (the drive waits for each before sample 0).
DRIVE_STATE_READERS: tuple[str, ...] = tuple(n for n in NODES if n != "drive")
#: After the run: SIGINT, then SIGTERM after this long [s] (the loop nodes; the recorder gets
#: RECORDER_GRACE_S to close its bag). Above every node's timing.stop_timeout, so a node stuck in
#: its teardown reports itself (stacks, exit 1) before it is escalated.
STOP_GRACE_S = 5.0
RECORDER_GRACE_S = 15.0
#: Parameter names of the recorder node (see dc_servo_friction/nodes/recorder.py).
RECORDER_OUTPUT_PARAM = "recorder.output"
RECORDER_STORAGE_PARAM = "recorder.storage"

_CONFIG_HEADER = """\
# Every parameter of the system with its default, in ROS 2 params-file form.
#
#   ros2 run dc_servo_friction drive --ros-args --params-file config/dc_servo.yaml
#   dc-servo simulate --config config/dc_servo.yaml     (dc-servo run --config ... as well)
#
# "/**" holds every key of the one schema (dc_servo_friction/core/schema/; `dc-servo params`
# lists units, ranges and descriptions); each node declares only the keys it uses (NODE_KEYS there)
# and ignores the others. There are no per-node sections on purpose: ROS lets a node's own section
# beat a command-line `-p key:=value`, so with this layout every `-p` wins over this file.
# Regenerate: python -c "from dc_servo_friction.system.plan import write_default_config as w; w()"
# test/nodes/test_nodes_config.py checks that this file equals the schema's defaults.
"""


def add_rt_priority(per_node: dict[str, dict[str, Any]], priority: int) -> None:
    """SCHED_FIFO at ``priority`` for the critical path, ``priority - 1`` for the recorder (0: none).

    All five nodes together need about 1.9 of this machine's 2 cores at 1 kHz. Under SCHED_FIFO for all
    of them the kernel's real-time throttling (95 % of each second) pauses the whole loop. The drive and
    the controller (about 1.05 cores) and the recorder (about 0.35, and it must keep up or the reliable
    keep-last history overwrites what it has not taken) stay below that; the model and the reference, which
    catch up on their own, keep ordinary scheduling (docs/timing.md).
    """
    if priority > 0:
        for n in CRITICAL_NODES:
            per_node.setdefault(n, {})["timing.rt_priority"] = priority
        if "recorder" in per_node:
            per_node["recorder"]["timing.rt_priority"] = max(1, priority - 1)


def node_command(name: str, bin_dir: Path | None = None) -> list[str]:
    """The command that starts node executable ``name``.

    ``bin_dir/name`` if given and present (an install), else the console script next to this
    Python, else ``python -m dc_servo_friction.nodes.<name>``.
    """
    for d in (bin_dir, Path(sys.executable).parent):
        if d is not None and (d / name).is_file() and os.access(d / name, os.X_OK):
            return [str(d / name)]
    return [sys.executable, "-m", f"dc_servo_friction.nodes.{name}"]


def ros_args(params: Mapping[str, Any]) -> list[str]:
    """``--ros-args -p key:=value ...`` for a mapping of parameters (booleans as ``true``/``false``)."""
    out = ["--ros-args"]
    for key, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        out += ["-p", f"{key}:={text}"]
    return out


def stop_rank(name: str) -> int:
    """Position of node ``name`` in :data:`STOP_ORDER` (other names after every node)."""
    return STOP_ORDER.index(name) if name in STOP_ORDER else len(STOP_ORDER)


def params_document(values: Mapping[str, Value], per_node: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A ROS params-file document: every schema value under ``/**``, then ``per_node``'s entries per node.

    Everything shared is under ``/**`` because rcl lets a node's own section beat a command-line
    ``-p`` (which it stores under ``/**``): a key repeated in a node section could not be overridden
    with ``-p``. Each node declares only the keys it uses (``NODE_KEYS``) and ignores the rest.
    """
    full = {spec.key: values.get(spec.key, spec.default) for spec in SCHEMA}
    doc: dict[str, Any] = {"/**": {"ros__parameters": nest(full)}}
    for node, params in per_node.items():
        if params:
            doc[node] = {"ros__parameters": nest(dict(params))}
    return doc


def write_default_config(path: str | Path = "config/dc_servo.yaml") -> None:
    """Write the defaults params file: every schema key under ``/**``, no per-node section."""
    import yaml

    from dc_servo_friction.core.schema import defaults

    d = defaults()
    doc = params_document(d, {})
    Path(path).write_text(_CONFIG_HEADER + yaml.safe_dump(doc, sort_keys=False, width=120), encoding="utf-8")


@dataclass(frozen=True)
class NodePlan:
    """What to start: the nodes in spawn order and the parameters of each.

    Attributes:
        nodes: Node executables in spawn order (a subset of :data:`NODES`).
        values: Schema values shared by every node (dotted keys).
        per_node: Node name -> parameters of that node only (dotted keys).
        bag: The recorder's output directory (None without the recorder).
    """

    nodes: tuple[str, ...]
    values: dict[str, Value]
    per_node: dict[str, dict[str, Any]]
    bag: Path | None

    def document(self) -> dict[str, Any]:
        """The ROS params-file document of this plan (:func:`params_document`)."""
        return params_document(self.values, self.per_node)

    def write(self, path: Path) -> Path:
        """Write :meth:`document` to ``path`` as YAML; return ``path``."""
        import yaml

        path.write_text(yaml.safe_dump(self.document(), sort_keys=False), encoding="utf-8")
        return path

    def command(
        self, name: str, params_file: Path, extra: Sequence[str] = (), bin_dir: Path | None = None
    ) -> list[str]:
        """The command line of node ``name``: its executable, the params file, then ``extra`` ROS arguments."""
        return [*node_command(name, bin_dir), "--ros-args", "--params-file", str(params_file), *extra]


def plan_nodes(
    values: Mapping[str, Value],
    timing: str = "lockstep",
    *,
    nodes: Iterable[str] | None = None,
    bag: Path | None = None,
    storage: str = "mcap",
    rt_priority: int = 0,
    extra_state_readers: int = 0,
) -> NodePlan:
    """Plan a run of ``nodes`` (default all five) in timing mode ``timing``.

    Args:
        values: Schema values (dotted keys); missing keys take their defaults.
        timing: ``timing.mode`` (one of :data:`~dc_servo_friction.core.names.TIMING_MODES`).
        nodes: Node names to start; spawn order is that of :data:`NODES` whatever the order given.
        bag: Bag directory of the recorder (required when the recorder is planned).
        storage: The recorder's storage plugin (one of :data:`~dc_servo_friction.core.names.STORAGES`).
        rt_priority: Real time only: SCHED_FIFO priority of the critical path (:func:`add_rt_priority`).
        extra_state_readers: ``drive/state`` subscribers the drive also waits for (in-process probes).

    Raises:
        ValueError: An unknown node, timing mode or storage, or a recorder without a bag.
    """
    chosen = set(NODES if nodes is None else nodes)
    unknown = chosen - set(NODES)
    if unknown or not chosen:
        msg = f"nodes: {sorted(unknown) or 'none'}: expected a non-empty subset of {', '.join(NODES)}"
        raise ValueError(msg)
    if timing not in TIMING_MODES or storage not in STORAGES:
        msg = f"timing {timing!r} / storage {storage!r}: expected one of {TIMING_MODES} / {STORAGES}"
        raise ValueError(msg)
    names = tuple(n for n in NODES if n in chosen)
    shared: dict[str, Value] = {**values, "timing.mode": validate_value("timing.mode", timing)}
    readers = sum(1 for n in names if n in DRIVE_STATE_READERS) + extra_state_readers
    per_node: dict[str, dict[str, Any]] = {}
    if "drive" in names:
        per_node["drive"] = {"timing.drive_state_subscribers": readers}
    for n in names:
        if n != "recorder":
            per_node.setdefault(n, {})["timing.lockstep_peers"] = lockstep_peers(names)
    if "recorder" in names:
        if bag is None:
            msg = "nodes: the recorder needs a bag directory"
            raise ValueError(msg)
        per_node["recorder"] = {RECORDER_OUTPUT_PARAM: str(bag), RECORDER_STORAGE_PARAM: storage}
        # Every data topic waits for its recorder subscription before the loop starts: sample 0 is in the bag.
        shared["timing.wait_subscribers"] = 1
    if timing == "realtime":
        # Lock-step is deterministic: priority would only make the loop outrun the recorder.
        add_rt_priority(per_node, rt_priority)
    else:
        for n in names:
            if n != "drive":
                per_node.setdefault(n, {})["use_sim_time"] = True
    return NodePlan(names, shared, per_node, bag if "recorder" in names else None)

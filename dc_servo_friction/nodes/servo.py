r"""The `servo` container: several loop nodes in one process (composition), for `ros2 run` and `dc-servo run`.

::

    ros2 run dc_servo_friction servo --nodes drive,controller,model,reference \
        --ros-args --params-file config/dc_servo.yaml
    ros2 run dc_servo_friction recorder --ros-args --params-file config/dc_servo.yaml   # its own process

Each node keeps its name, parameters, topics and diagnostics (``ros2 node list`` shows every one of
them); the nodes run the same code as in processes of their own, on one EventsExecutor, one loop
after the other in one thread (:mod:`dc_servo_friction.nodes.host`). Messages between them stay in
the process: Fast DDS delivers to a reader of the same participant without the network. The drive's
loop comes first after every wait: it keeps the deadlines.

ROS arguments after ``--ros-args`` apply to every hosted node (a params file's node sections to
their node; ``-r __ns:=/axis1`` to all). A remap that renames a node must name it
(``-r drive:__node:=drive1``). The recorder is not hosted: its per-message work and its bag would
share the loop's thread (docs/timing.md); start it as a process of its own.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from dc_servo_friction.core.names import COMPOSABLE_NODES, CONTAINER_NAME
from dc_servo_friction.nodes.base import ServoNode
from dc_servo_friction.nodes.process import EXIT_CONFIG, run_nodes

#: Order in which the container builds the nodes and resumes their loops: the drive first (deadlines).
HOST_ORDER: tuple[str, ...] = COMPOSABLE_NODES


def factory(name: str) -> Callable[[], ServoNode]:
    """The class of loop node ``name`` (imported when asked, so ``--help`` stays fast)."""
    if name == "drive":
        from dc_servo_friction.nodes.drive import DriveNode

        return DriveNode
    if name == "controller":
        from dc_servo_friction.nodes.controller import ControllerNode

        return ControllerNode
    if name == "model":
        from dc_servo_friction.nodes.model import ModelNode

        return ModelNode
    from dc_servo_friction.nodes.reference import ReferenceNode

    return ReferenceNode


def parse_nodes(text: str) -> tuple[str, ...]:
    """``drive,controller,...`` -> the nodes in :data:`HOST_ORDER`.

    Raises:
        ValueError: An unknown node, the recorder, a repeated node, or none; the message says which.
    """
    names = [n.strip() for n in text.split(",") if n.strip()]
    if "recorder" in names:
        msg = (
            "--nodes: the recorder is not hosted (its bag work would share the loop's thread); "
            f"start it on its own: ros2 run dc_servo_friction recorder. Hostable: {','.join(HOST_ORDER)}"
        )
        raise ValueError(msg)
    unknown = [n for n in names if n not in HOST_ORDER]
    if unknown or not names or len(set(names)) != len(names):
        what = f"unknown {', '.join(unknown)}" if unknown else ("none given" if not names else "a node named twice")
        msg = f"--nodes {text!r}: {what}; expected a comma-separated subset of {','.join(HOST_ORDER)}"
        raise ValueError(msg)
    return tuple(n for n in HOST_ORDER if n in names)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction servo --nodes ...`."""
    args = list(sys.argv if argv is None else argv)
    own = args[1 : args.index("--ros-args")] if "--ros-args" in args else args[1:]
    parser = argparse.ArgumentParser(
        prog=CONTAINER_NAME,
        description="Host several dc_servo_friction loop nodes in one process (composition).",
        epilog="ROS arguments follow --ros-args, as for every node: --ros-args --params-file FILE -p key:=value",
    )
    parser.add_argument(
        "--nodes",
        default=",".join(HOST_ORDER),
        metavar="LIST",
        help=f"comma-separated nodes to host (default {','.join(HOST_ORDER)}; not the recorder)",
    )
    ns = parser.parse_args(own)
    try:
        names = parse_nodes(ns.nodes)
    except ValueError as exc:
        print(f"{CONTAINER_NAME}: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    return run_nodes(CONTAINER_NAME, [(n, factory(n)) for n in names], args)


if __name__ == "__main__":
    sys.exit(main())

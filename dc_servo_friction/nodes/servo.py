"""The `servo` executable: several loop nodes in one process (ROS composition), one executor, one loop.

``ros2 run dc_servo_friction servo --nodes drive,controller,model,reference --ros-args --params-file run.yaml``
(``--nodes`` may also follow the ROS arguments after ``--``).

Each node keeps its own name, parameters (the params file's ``/**`` section and its own section;
``-p key:=value`` reaches every hosted node that declares ``key``), topics, diagnostics and timing report;
``ros2 node list`` shows each. Messages still go through the middleware (rclpy has no intra-process
path), but drive, controller and followers share one thread: the drive's timing loop spins the shared
executor (:mod:`dc_servo_friction.nodes.host`), so the round trip drive -> controller -> drive needs no
scheduling of a second process. The recorder is not hosted here: its bag writer and its per-message
work would share the loop's thread and core, so it stays a process of its own (`recorder`).

Exit codes as a node's: 0 after a stop request or the reference's end, 2 for a bad parameter or a bad
``--nodes``, 1 from the stop watchdog.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from dc_servo_friction.core.names import COMPOSABLE_NODES
from dc_servo_friction.nodes.base import ServoNode
from dc_servo_friction.nodes.process import EXIT_CONFIG, run_nodes


def factories() -> dict[str, Callable[[], ServoNode]]:
    """Node name -> its class, for every node the container can host (imported on demand)."""
    from dc_servo_friction.nodes.controller import ControllerNode
    from dc_servo_friction.nodes.drive import DriveNode
    from dc_servo_friction.nodes.model import ModelNode
    from dc_servo_friction.nodes.reference import ReferenceNode

    made: dict[str, Callable[[], ServoNode]] = {
        "model": ModelNode,
        "controller": ControllerNode,
        "reference": ReferenceNode,
        "drive": DriveNode,
    }
    return {n: made[n] for n in COMPOSABLE_NODES}


def parse_nodes(text: str) -> list[str]:
    """``drive,controller,...`` -> the node names, in :data:`COMPOSABLE_NODES` order.

    Raises:
        ValueError: an empty list, a repeated name, or a name the container cannot host.
    """
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = sorted(set(names) - set(COMPOSABLE_NODES))
    if bad or not names or len(set(names)) != len(names):
        msg = (
            f"--nodes {text!r}: expected distinct names among {', '.join(COMPOSABLE_NODES)}"
            + (f" ({', '.join(bad)} cannot be hosted; the recorder runs as its own executable)" if bad else "")
        )
        raise ValueError(msg)
    return [n for n in COMPOSABLE_NODES if n in names]


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction servo --nodes a,b,... [--ros-args ...]`."""
    from rclpy.utilities import remove_ros_args

    args = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="servo", description="Host several dc_servo_friction nodes in one process (one executor)."
    )
    parser.add_argument(
        "--nodes",
        default=",".join(COMPOSABLE_NODES),
        help=f"comma-separated nodes to host (default: {','.join(COMPOSABLE_NODES)})",
    )
    ours = parser.parse_args(remove_ros_args(args)[1:])
    try:
        names = parse_nodes(ours.nodes)
    except ValueError as exc:
        print(f"servo: error: {exc}", file=sys.stderr, flush=True)
        return EXIT_CONFIG
    made = factories()
    return run_nodes("servo", [made[n] for n in names], args)


if __name__ == "__main__":
    sys.exit(main())

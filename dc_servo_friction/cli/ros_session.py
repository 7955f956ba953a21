"""The rclpy session of the commands that join the ROS graph (`dc-servo echo`, `dc-servo topics`).

The command, not rclpy, owns SIGINT and SIGTERM: rclpy starts without its signal handlers, and a
signal only appends its number to :attr:`RosSession.stop`, so the command's loop ends on its next
turn and everything is shut down in order. rclpy is imported only when a session starts.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any


@dataclass
class RosSession:
    """One node on its own executor, and the signals received so far.

    Attributes:
        node: The rclpy node.
        executor: A single-threaded executor spinning :attr:`node`.
        stop: Numbers of the SIGINT/SIGTERM received (empty: keep going); a command may append too.
    """

    node: Any
    executor: Any
    stop: list[int]


@contextmanager
def ros_session(node_name: str) -> Iterator[RosSession]:
    """Start rclpy without its signal handlers; yield node ``node_name`` on its executor.

    On exit the node is destroyed (if the body returned), rclpy is shut down and the previous
    SIGINT/SIGTERM handlers come back, also when the body raised.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import try_shutdown

    stop: list[int] = []
    from dc_servo_friction.rosenv import apply_network_defaults

    apply_network_defaults()
    rclpy.init(args=[node_name], signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda signum, _f: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = rclpy.create_node(node_name)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        yield RosSession(node, executor, stop)
        node.destroy_node()
    finally:
        try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)

"""The system of node processes, for launch-free scripts and tests (and ``dc-servo run``).

* :class:`ServoSystem` (:mod:`~dc_servo_friction.system.servo`): start all five nodes or a subset in a
  private ROS domain on loopback, wait until they are ready or the reference is done, stop them in
  order and get the bag.
* :class:`Probe` (:mod:`~dc_servo_friction.system.probe`): an in-process node with its own rclpy
  Context that records and publishes the system's topics.
* :mod:`~dc_servo_friction.system.plan`: the node plan (nodes, stop order, parameters file, command
  lines, real-time priorities); :mod:`~dc_servo_friction.system.process`: the child processes;
  :mod:`~dc_servo_friction.system.stop`: stopping them one at a time.
* :mod:`~dc_servo_friction.system.pytest_plugin`: pytest fixtures ``servo_system`` and ``servo_probe``.
* :mod:`~dc_servo_friction.system.flood`: a flood of oversized JointStates from a probe, and a process's RSS.

Importing this package does not import rclpy; a :class:`Probe` does when it is created. See
docs/examples/README.md and docs/examples/test_servo_system.py.
"""

from __future__ import annotations

from dc_servo_friction.system.plan import NODES, STOP_ORDER, NodePlan, plan_nodes
from dc_servo_friction.system.probe import Probe, joint_state_msg, stamps_ns
from dc_servo_friction.system.process import NodeProcess
from dc_servo_friction.system.servo import NodeError, ServoSystem

__all__ = [
    "NODES",
    "STOP_ORDER",
    "NodeError",
    "NodePlan",
    "NodeProcess",
    "Probe",
    "ServoSystem",
    "joint_state_msg",
    "plan_nodes",
    "stamps_ns",
]

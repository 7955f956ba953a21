"""Launch one axis: drive, model, controller, reference (and the recorder when ``bag:=DIR`` is given).

    ros2 launch dc_servo_friction dc_servo.launch.py timing:=lockstep compensation:=model_following
    ros2 launch dc_servo_friction dc_servo.launch.py namespace:=/axis1 bag:=out/bag1 params_file:=my.yaml
    ros2 launch dc_servo_friction dc_servo.launch.py layout:=composed timing:=realtime bag:=out/bag2

``ros2 launch dc_servo_friction dc_servo.launch.py --show-args`` lists the arguments. What runs, with
which parameters, is decided by :func:`dc_servo_friction.launching.launch_plan`; this file only turns
that plan into ``launch_ros`` actions. The launch ends when the reference node exits after its last
sample; Ctrl-C stops every node at once.
"""

from __future__ import annotations

import atexit
import os
import tempfile
from typing import Any

import yaml
from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from dc_servo_friction.launching import LAUNCH_ARGUMENTS, PACKAGE, launch_plan


def _nodes(context: LaunchContext) -> list[Node]:
    arg = {a.name: LaunchConfiguration(a.name).perform(context) for a in LAUNCH_ARGUMENTS}
    params_file = arg["params_file"] or os.path.join(get_package_share_directory(PACKAGE), "config", "dc_servo.yaml")
    plan = launch_plan(
        params_file, arg["timing"], arg["compensation"], arg["bag"], arg["storage"], layout=arg["layout"]
    )
    nodes = []
    for entry in plan:
        extra: dict[str, Any] = {}
        if entry.ends_run:
            extra["on_exit"] = Shutdown(reason=f"{entry.executable} finished the run")
        if entry.hosted:
            # The container: no node name (it would rename every hosted node); each node's overrides in a
            # section of its own, as a second params file.
            with tempfile.NamedTemporaryFile("w", suffix=".yaml", prefix="dc_servo_", delete=False) as f:
                yaml.safe_dump(entry.params_document(), f)
            atexit.register(os.unlink, f.name)  # read by the container at its start; gone with the launch
            extra.update(arguments=entry.arguments(), parameters=[params_file, f.name])
        else:
            extra.update(name=entry.executable, parameters=[params_file, entry.parameters])
        nodes.append(
            Node(
                package=PACKAGE,
                executable=entry.executable,
                namespace=arg["namespace"],
                output="screen",
                emulate_tty=True,
                **extra,
            )
        )
    return nodes


def generate_launch_description() -> LaunchDescription:
    """The launch arguments and, once they are known, the nodes."""
    arguments = [
        DeclareLaunchArgument(a.name, default_value=a.default, description=a.description) for a in LAUNCH_ARGUMENTS
    ]
    return LaunchDescription([*arguments, OpaqueFunction(function=_nodes)])

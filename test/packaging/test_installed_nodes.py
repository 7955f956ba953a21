"""The executables of the pip and colcon installs start (each alone, waiting for its peers) and answer SIGINT.

The same check as test/nodes/test_nodes_start.py, on the installs of test/packaging/conftest.py, with the
executables resolved the way ``ros2 run`` resolves them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import NODE_EXES, start_all_and_sigint

from dc_servo_friction.rosenv import ros_env


@pytest.mark.parametrize("install", ["pip_prefix", "colcon_install"])
def test_installed_executables_start_and_stop_on_sigint(
    request: pytest.FixtureRequest, tmp_path: Path, install: str
) -> None:
    inst = request.getfixturevalue(install)
    env = dict(inst.env)
    env.update({k: v for k, v in ros_env(force_localhost=True).items() if k.startswith("ROS_")})
    env["PYTHONUNBUFFERED"] = "1"
    start_all_and_sigint({exe: [str(inst.executable(exe))] for exe in NODE_EXES}, env, tmp_path)

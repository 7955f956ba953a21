"""Each executable starts (alone, it waits for its peers and says so) and answers SIGINT with exit 0.

Run from this venv's console scripts; test/packaging/test_installed_nodes.py does the same with the pip and
colcon installs.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nodes_support import NODE_EXES, start_all_and_sigint

from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.rosenv import ros_env

EXES = (*NODE_EXES, "recorder")


def _env() -> dict[str, str]:
    env = ros_env(domain_id=fresh_domain(), force_localhost=True)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def test_venv_executables_start_and_stop_on_sigint(tmp_path: Path) -> None:
    from dc_servo_friction.system.plan import node_command

    start_all_and_sigint({exe: node_command(exe) for exe in EXES}, _env(), tmp_path)

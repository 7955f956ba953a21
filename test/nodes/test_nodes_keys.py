"""Each node declares exactly its key set (core.schema.NODE_KEYS); the drive has no controller gain.

The nodes are built in one child process (its own rclpy context per node, fresh domain, localhost):
constructing a node declares its parameters, nothing runs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("rclpy")


from dc_servo_friction.core.schema import NODE_KEYS, SCHEMA, keys_for_node
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.rosenv import ros_env

BUILD_EACH_NODE = """
import json, sys
import rclpy
from dc_servo_friction.nodes.controller import ControllerNode
from dc_servo_friction.nodes.drive import DriveNode
from dc_servo_friction.nodes.model import ModelNode
from dc_servo_friction.nodes.recorder import RecorderNode
from dc_servo_friction.nodes.reference import ReferenceNode

out = {}
for name, cls in (("drive", DriveNode), ("controller", ControllerNode), ("model", ModelNode),
                  ("reference", ReferenceNode), ("recorder", RecorderNode)):
    rclpy.init(args=["--ros-args", "-p", f"recorder.output:={sys.argv[1]}/bag-{name}"])
    node = cls()
    out[name] = sorted(node._parameters)
    if name == "recorder":
        node.rec.close()
    node.destroy_node()
    rclpy.shutdown()
print("KEYS " + json.dumps(out), flush=True)
"""

#: ROS's own parameters every rclpy node declares.
ROS_OWN = {"use_sim_time", "start_type_description_service"}


@pytest.fixture(scope="module")
def declared(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[str]]:
    tmp: Path = tmp_path_factory.mktemp("keys")
    env = ros_env(domain_id=fresh_domain(), force_localhost=True)
    code = textwrap.dedent(BUILD_EACH_NODE)
    proc = subprocess.run(
        [sys.executable, "-c", code, str(tmp)], env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("KEYS "))
    return dict(json.loads(line.removeprefix("KEYS ")))


@pytest.mark.parametrize("node", list(NODE_KEYS))
def test_each_node_declares_exactly_its_key_set(declared: dict[str, list[str]], node: str) -> None:
    assert set(declared[node]) - ROS_OWN == set(keys_for_node(node))


def test_the_drive_declares_the_plant_and_no_controller_parameter(declared: dict[str, list[str]]) -> None:
    drive = set(declared["drive"]) - ROS_OWN
    assert {s.key for s in SCHEMA if s.key.startswith(("drive.", "friction."))} <= drive
    # The sample rate is the plant's integration period; every other control.* key is the controller's.
    assert {k for k in drive if k.startswith("control.")} == {"control.rate_hz"}
    assert not {k for k in drive if k.startswith(("compensation.", "nominal.", "reference.", "recorder."))}
    assert "timing.model_timeout" not in drive and "timing.command_timeout" in drive


def test_the_controller_declares_no_recorder_key_and_the_model_keeps_the_controller_keys(
    declared: dict[str, list[str]],
) -> None:
    assert not [k for k in declared["controller"] if k.startswith("recorder.")]
    model = set(declared["model"])
    # The model runs the no-load loop with the same controller: it needs control.* and compensation.*.
    assert {s.key for s in SCHEMA if s.key.startswith(("control.", "compensation."))} <= model
    assert {k for k in declared["recorder"] if k.startswith("recorder.")} == {
        s.key for s in SCHEMA if s.key.startswith("recorder.")
    }


def test_every_schema_key_is_declared_by_some_node() -> None:
    used = {k for keys in NODE_KEYS.values() for k in keys}
    assert used == {s.key for s in SCHEMA}

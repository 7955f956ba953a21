"""`dc-servo echo` prints `ros2 topic echo`'s YAML form; `dc-servo topics` lists live topics and rates."""

from __future__ import annotations

import time
from pathlib import Path

from bag_support import start_process

from dc_servo_friction.cli.echo import format_message
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe as RosProbe
from dc_servo_friction.system import joint_state_msg

EXPECTED = """header:
  stamp:
    sec: 1
    nanosec: 500000000
  frame_id: ''
name:
- motor
position:
- 0.25
velocity:
- -1.5
effort:
- 3.0
---"""


def test_format_is_that_of_ros2_topic_echo() -> None:
    msg = joint_state_msg(1_500_000_000, 0.25, -1.5, 3.0)
    assert format_message(msg) == EXPECTED
    assert format_message(msg, "effort") == "- 3.0\n---"
    assert format_message(msg, "header.stamp.sec") == "1\n---"


def test_echo_once_field_and_live_topics(tmp_path: Path) -> None:
    domain = fresh_domain()
    probe = RosProbe(domain)
    try:
        pub = probe.node.create_publisher(type(joint_state_msg(0, 0, 0, 0)), "/drive/state", probe.qos())
        cli = "dc_servo_friction.cli.main"
        procs = {
            "full": start_process([cli, "echo", "drive/state", "--once", "--timeout", "30"], domain, tmp_path, "full"),
            "field": start_process(
                [cli, "echo", "/drive/state", "--once", "--field", "effort", "--timeout", "30"],
                domain,
                tmp_path,
                "field",
            ),
            "topics": start_process([cli, "topics", "--duration", "10"], domain, tmp_path, "topics"),  # 5 s discovery
        }
        k = 0
        end = time.monotonic() + 60.0
        next_pub = time.monotonic()
        while any(p.poll() is None for p in procs.values()):
            assert time.monotonic() < end, "echo/topics did not finish"
            now = time.monotonic()
            if now >= next_pub:
                pub.publish(joint_state_msg(1_500_000_000, 0.25, -1.5, 3.0))
                k += 1
                next_pub = now + 0.01  # 100 Hz
            probe.executor.spin_once(timeout_sec=max(0.0, next_pub - time.monotonic()))
        for name, p in procs.items():
            assert p.returncode == 0, (name, (tmp_path / f"{name}.err").read_text())
        assert (tmp_path / "full.out").read_text() == EXPECTED + "\n"
        assert (tmp_path / "field.out").read_text() == "- 3.0\n---\n"
        live = (tmp_path / "topics.out").read_text()
        assert "contract" in live and "controller/compensation" in live
        line = next((x for x in live.splitlines() if x.strip().startswith("/drive/state")), None)
        assert line is not None, f"dc-servo topics did not list the live /drive/state:\n{live}"
        rate = float(line.split()[-2])
        assert 40.0 <= rate <= 160.0, line
    finally:
        probe.close()

"""`dc-servo play`: a bag republished with its timing is received in full by a test subscriber."""

from __future__ import annotations

from pathlib import Path

from bag_support import short_run, start_process, stop_process

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.bag.writer import write_result_bag
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe as RosProbe


def test_play_republishes_the_bag_and_stops_on_sigint(tmp_path: Path) -> None:
    from sensor_msgs.msg import JointState

    bag = write_result_bag(short_run("inverse_model", 0.3), tmp_path / "bag")
    data = read_bag(bag)
    n = data.stamp_ns.size
    domain = fresh_domain()
    probe = RosProbe(domain)
    started = []
    try:
        states = probe.subscribe("/drive/state", JointState)
        commands = probe.subscribe("/drive/command", JointState)
        args = ["dc_servo_friction.cli.main", "play", str(bag), "--topics", "drive/state", "drive/command"]
        once = start_process([*args, "--wait", "20", "--rate", "4"], domain, tmp_path, "play")
        started.append(once)
        try:
            probe.wait_for(lambda: len(states) >= n and len(commands) >= n, 40.0, "every played message")
        except AssertionError as exc:
            got = f"{len(states)} / {len(commands)} of {n}; play: {(tmp_path / 'play.err').read_text()[-2000:]!r}"
            raise AssertionError(f"{exc}: {got}") from None
        assert once.wait(timeout=20) == 0, (tmp_path / "play.err").read_text()
        stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in states]
        assert stamps == data.stamp_ns.tolist()
        assert [m.position[0] for m in states] == data.signals["theta"].tolist()
        assert [m.effort[0] for m in commands] == data.signals["voltage"].tolist()
        # --loop plays again until SIGINT, which ends it with exit 0.
        looping = start_process([*args, "--wait", "20", "--rate", "10", "--loop"], domain, tmp_path, "loop")
        started.append(looping)
        probe.wait_for(lambda: len(states) > 2 * n + 10, 40.0, "a second round of --loop")
        assert stop_process(looping) == 0, (tmp_path / "loop.err").read_text()
        assert "interrupted" in (tmp_path / "loop.err").read_text()
    finally:
        for proc in started:  # a failed wait leaves it running: stop it (our own process, by PID)
            stop_process(proc)
        probe.close()

"""Example: launch-free tests of the servo system with the fixtures of ``dc_servo_friction.system``.

Run it from any directory (the package installed, or ``.venv`` of a checkout)::

    python -m pytest docs/examples/test_servo_system.py

Each test gets a ROS domain of its own on loopback; the systems it starts are stopped at teardown,
one node at a time, the recorder last. The same works without pytest::

    from dc_servo_friction.system import ServoSystem

    with ServoSystem(timing="lockstep", out="out/example", values={"reference.duration": 0.3}) as system:
        system.wait_done()
    print(system.codes, system.bag)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from sensor_msgs.msg import JointState

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.core.engine import simulate
from dc_servo_friction.system import ServoSystem, stamps_ns

pytest_plugins = ["dc_servo_friction.system.pytest_plugin"]

SAMPLES = 200


def test_whole_system_records_what_the_offline_engine_computes(servo_system: Callable[..., ServoSystem]) -> None:
    """All five nodes in lock-step: the bag holds every sample of the offline engine's run.

    The drive keeps stepping until it is stopped, so the bag goes on past the reference's end.
    """
    system = servo_system(timing="lockstep", values={"reference.duration": 0.3})
    system.wait_done()
    codes = system.stop()
    assert codes == dict.fromkeys(system.plan.nodes, 0)
    assert system.bag is not None
    run = read_bag(system.bag)
    expected = simulate(system.config).signals
    n = expected["t"].size
    assert run.stamp_ns.size >= n
    np.testing.assert_array_equal(run.stamp_ns[:n], np.round(expected["t"] * 1e9).astype(np.int64))
    np.testing.assert_allclose(run.signals["theta"][:n], expected["theta"], rtol=0, atol=1e-9)


def test_drive_and_controller_alone_follow_the_offline_engine(servo_system: Callable[..., ServoSystem]) -> None:
    """Two nodes only: no reference node ends the run; a probe records drive/state from sample 0 on."""
    system = servo_system(
        timing="lockstep",
        nodes=["drive", "controller"],
        values={"compensation.mode": "none"},
        probe_readers=1,
    )
    probe = system.probe()
    states = probe.record("drive/state", JointState)
    system.wait_ready(timeout=60.0)
    probe.wait_for(lambda: len(states) >= SAMPLES, 60.0, f"{SAMPLES} drive/state samples")
    codes = system.stop()
    assert codes == {"controller": 0, "drive": 0}
    dt_ns = round(system.config.control.dt_s * 1e9)
    assert [round(s / dt_ns) for s in stamps_ns(states[:SAMPLES])] == list(range(SAMPLES))
    theta = np.array([m.position[0] for m in states[:SAMPLES]])
    np.testing.assert_allclose(theta, simulate(system.config).signals["theta"][:SAMPLES], rtol=0, atol=1e-9)

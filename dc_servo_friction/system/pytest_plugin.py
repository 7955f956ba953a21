"""pytest fixtures for tests of the servo system: a private domain, started systems, a probe.

Enable them in a test module or in the root ``conftest.py`` of a test suite::

    pytest_plugins = ["dc_servo_friction.system.pytest_plugin"]

The plugin is opt-in (no ``pytest11`` entry point): an entry point would load it into every pytest
run of every environment the package is installed in, a ROS workspace's shared Python included.

* ``servo_domain``: a ROS domain id of this test alone (:func:`~dc_servo_friction.rosenv.private_domain_id`).
* ``servo_system``: a factory; ``servo_system(timing="lockstep", nodes=[...], values={...})`` starts a
  :class:`~dc_servo_friction.system.ServoSystem` in ``servo_domain`` with its run directory under
  ``tmp_path``, and the fixture stops every one it started at teardown (in order, the recorder last).
* ``servo_probe``: a :class:`~dc_servo_friction.system.Probe` on ``servo_domain``, closed at teardown.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from dc_servo_friction.rosenv import private_domain_id
from dc_servo_friction.system.probe import Probe
from dc_servo_friction.system.servo import ServoSystem


@pytest.fixture
def servo_domain() -> int:
    """A ROS domain id for this test alone."""
    return private_domain_id()


@pytest.fixture
def servo_system(tmp_path: Path, servo_domain: int) -> Iterator[Callable[..., ServoSystem]]:
    """Factory of started systems (keyword arguments of ServoSystem); each is stopped at teardown."""
    systems: list[ServoSystem] = []

    def start(**options: Any) -> ServoSystem:
        options.setdefault("out", tmp_path / f"system{len(systems)}")
        options.setdefault("domain_id", servo_domain)
        system = ServoSystem(**options)
        systems.append(system)
        return system.start()

    yield start
    for system in reversed(systems):
        system.stop()


@pytest.fixture
def servo_probe(servo_domain: int) -> Iterator[Probe]:
    """A probe on ``servo_domain`` (the domain of ``servo_system``)."""
    probe = Probe(servo_domain)
    yield probe
    probe.close()

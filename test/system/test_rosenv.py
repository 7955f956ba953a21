"""Network defaults: loopback-only discovery unless the user chose a range, in every process of ours."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dc_servo_friction import rosenv
from dc_servo_friction.rosenv import (
    LOOPBACK_MARK,
    LOOPBACK_PROFILE,
    PROFILE_ENV,
    QOS_FROM_XML_ENV,
    apply_network_defaults,
    ros_env,
    user_env,
)

RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def unset(monkeypatch: pytest.MonkeyPatch, *names: str) -> None:
    """Unset ``names`` so that the monkeypatch also removes them again if the test sets them."""
    for name in names:
        monkeypatch.setenv(name, "")  # recorded as absent or with its value: restored after the test
        monkeypatch.delenv(name)


def test_apply_network_defaults_sets_loopback_when_unset(monkeypatch: pytest.MonkeyPatch) -> None:
    unset(monkeypatch, RANGE, PROFILE_ENV, LOOPBACK_MARK)
    apply_network_defaults()
    assert user_env(dict(os.environ))[RANGE] == "LOCALHOST"
    assert ros_env({})[RANGE] == "LOCALHOST"  # the same default as the processes dc-servo run starts


def test_apply_network_defaults_keeps_the_users_range(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(RANGE, "SUBNET")
    apply_network_defaults()
    assert os.environ[RANGE] == "SUBNET"
    assert ros_env()[RANGE] == "SUBNET"


# --- loopback sockets: the package's Fast DDS profile where loopback is the only wish --------------------

PROFILE_VARS = (
    PROFILE_ENV,
    "FASTDDS_DEFAULT_PROFILES_FILE",
    LOOPBACK_MARK,
    "ROS_STATIC_PEERS",
    "ROS_LOCALHOST_ONLY",
    QOS_FROM_XML_ENV,
    "RMW_FASTRTPS_PUBLICATION_MODE",
)


@pytest.fixture
def loopback_only(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    """A process of ours, the loopback range and nothing else of the network set (all restored after)."""
    monkeypatch.setattr(rosenv, "_own_process", [True])
    monkeypatch.setenv(RANGE, "LOCALHOST")
    unset(monkeypatch, "RMW_IMPLEMENTATION", *PROFILE_VARS)
    return monkeypatch


def test_loopback_range_alone_loads_the_loopback_profile(loopback_only: pytest.MonkeyPatch) -> None:
    apply_network_defaults()
    assert os.environ[RANGE] == "SYSTEM_DEFAULT"  # not the rmw's LOCALHOST participant (binds 0.0.0.0)
    assert Path(os.environ[PROFILE_ENV]) == LOOPBACK_PROFILE
    assert os.environ[QOS_FROM_XML_ENV] == "1"  # the profile's endpoint QoS (readers free what they held)
    assert LOOPBACK_PROFILE.is_file()
    apply_network_defaults()  # twice: the same
    assert os.environ[LOOPBACK_MARK] == "LOCALHOST"
    child = ros_env()  # a child gets the variables as the user set them, and applies the defaults itself
    assert child[RANGE] == "LOCALHOST"
    assert PROFILE_ENV not in child
    assert QOS_FROM_XML_ENV not in child
    assert LOOPBACK_MARK not in child


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("ROS_STATIC_PEERS", "192.0.2.7"),  # a peer beyond loopback: the rmw's participant reaches it
        (PROFILE_ENV, "/a/profile/of/theirs.xml"),
        ("FASTDDS_DEFAULT_PROFILES_FILE", "/a/profile/of/theirs.xml"),
        ("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp"),
        ("ROS_LOCALHOST_ONLY", "1"),
        (QOS_FROM_XML_ENV, "1"),  # endpoint QoS from a profile of theirs
        ("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS"),  # the profile's QoS would ignore it
    ],
)
def test_any_other_network_wish_keeps_the_rmws_loopback(
    loopback_only: pytest.MonkeyPatch, name: str, value: str
) -> None:
    loopback_only.setenv(name, value)
    apply_network_defaults()
    assert os.environ[RANGE] == "LOCALHOST"
    assert LOOPBACK_MARK not in os.environ
    assert os.environ.get(PROFILE_ENV) == (value if name == PROFILE_ENV else None)
    assert os.environ.get(QOS_FROM_XML_ENV) == (value if name == QOS_FROM_XML_ENV else None)


def test_a_process_that_is_not_ours_keeps_the_rmws_loopback(loopback_only: pytest.MonkeyPatch) -> None:
    # It may have had a participant already, which read Fast DDS's profile file: the system default
    # without the profile would be multicast on every interface.
    loopback_only.setattr(rosenv, "_own_process", [False])
    apply_network_defaults()
    assert os.environ[RANGE] == "LOCALHOST"
    assert PROFILE_ENV not in os.environ


def test_without_the_profile_file_the_rmws_loopback_stays(loopback_only: pytest.MonkeyPatch, tmp_path: Path) -> None:
    loopback_only.setattr(rosenv, "LOOPBACK_PROFILE", tmp_path / "missing.xml")  # an install without it
    apply_network_defaults()
    assert os.environ[RANGE] == "LOCALHOST"
    assert PROFILE_ENV not in os.environ

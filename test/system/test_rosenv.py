"""Network defaults: loopback-only discovery unless the user chose a range, in every process of ours."""

from __future__ import annotations

import os

import pytest

from dc_servo_friction.rosenv import apply_network_defaults, ros_env

RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def test_apply_network_defaults_sets_loopback_when_unset(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(RANGE, raising=False)
    apply_network_defaults()
    assert os.environ[RANGE] == "LOCALHOST"
    assert ros_env({})[RANGE] == "LOCALHOST"  # the same default as the processes dc-servo run starts


def test_apply_network_defaults_keeps_the_users_range(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(RANGE, "SUBNET")
    apply_network_defaults()
    assert os.environ[RANGE] == "SUBNET"
    assert ros_env()[RANGE] == "SUBNET"

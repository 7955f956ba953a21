"""The length limit of serialized JointStates: every message of the contract passes, an oversized one does not."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message

from dc_servo_friction.contract import DRIVE_STATE_LONGEST, JOINT_NAME, JOINT_STATE_FIELDS
from dc_servo_friction.nodes.messages import MAX_JOINT_STATE_BYTES, check_joint_state, joint_state


def _longest_valid(frame_id: str) -> bytes:
    msg = joint_state()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec = 2**31 - 1
    for name in JOINT_STATE_FIELDS:
        setattr(msg, name, [1.0e300] * DRIVE_STATE_LONGEST.get(name, 1))
    assert check_joint_state(msg, JOINT_STATE_FIELDS, DRIVE_STATE_LONGEST) is None
    assert list(msg.name) == [JOINT_NAME]
    return serialize_message(msg)


def test_the_longest_message_of_the_contract_is_well_under_the_limit() -> None:
    # Even with a frame_id of 1000 characters (ROS frame names are short) it fits three times over.
    assert len(_longest_valid("")) < 200
    assert len(_longest_valid("f" * 1000)) < MAX_JOINT_STATE_BYTES / 3


def test_an_array_of_a_thousand_entries_is_over_it() -> None:
    msg = joint_state()
    msg.effort = [0.0] * 1000
    assert len(serialize_message(msg)) > MAX_JOINT_STATE_BYTES

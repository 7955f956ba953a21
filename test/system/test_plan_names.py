"""Every order of nodes in the plan is an order of the one list of node names (core.names.NODE_NAMES)."""

from __future__ import annotations

from dc_servo_friction.core.names import NODE_NAMES
from dc_servo_friction.core.schema import NODE_KEYS
from dc_servo_friction.system.plan import CRITICAL_NODES, DRIVE_STATE_READERS, NODES, STOP_ORDER, stop_rank


def test_spawn_order_starts_the_recorder_first_and_the_drive_last() -> None:
    assert sorted(NODES) == sorted(NODE_NAMES)
    assert NODES == ("recorder", "model", "controller", "reference", "drive")


def test_stop_order_stops_the_critical_path_first_and_the_recorder_last() -> None:
    assert sorted(STOP_ORDER) == sorted(NODE_NAMES)
    assert STOP_ORDER[: len(CRITICAL_NODES)] == CRITICAL_NODES == ("drive", "controller")
    assert STOP_ORDER[-1] == "recorder"
    assert [stop_rank(n) for n in STOP_ORDER] == list(range(len(NODE_NAMES)))
    assert stop_rank("not-a-node") == len(NODE_NAMES)


def test_every_node_but_the_drive_reads_drive_state_and_every_node_has_a_key_set() -> None:
    assert sorted(DRIVE_STATE_READERS) == sorted(set(NODE_NAMES) - {"drive"})
    assert sorted(NODE_KEYS) == sorted(NODE_NAMES)

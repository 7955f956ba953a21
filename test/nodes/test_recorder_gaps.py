"""The recorder counts missing samples: gaps in the sample stamps k dt (no ROS needed).

Messages are serialised independently by rosbags (Jazzy typestore), so the stamp parser is checked
against a real CDR encoder, in both byte orders' encapsulation as written by rosbags (little endian).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.bag.codec import leading_stamp_ns
from dc_servo_friction.bag.recording import BagRecorder, GapCounter

TS = get_typestore(Stores.ROS2_JAZZY)
PERIOD_NS = 1_000_000
JOINT_STATE = "sensor_msgs/msg/JointState"


def joint_state_cdr(stamp_ns: int) -> bytes:
    js = TS.types["sensor_msgs/msg/JointState"]
    header = TS.types["std_msgs/msg/Header"]
    time_t = TS.types["builtin_interfaces/msg/Time"]
    msg = js(
        header=header(stamp=time_t(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id=""),
        name=["motor"],
        position=np.array([0.1]),
        velocity=np.array([0.2]),
        effort=np.array([0.3]),
    )
    return bytes(TS.serialize_cdr(msg, JOINT_STATE))


@pytest.mark.parametrize("stamp_ns", [0, 999_999_999, 1_000_000_000, 12_345 * PERIOD_NS, 2**31 * 1_000_000_000 - 1])
def test_stamp_is_read_from_the_cdr_header(stamp_ns: int) -> None:
    assert leading_stamp_ns(joint_state_cdr(stamp_ns), -1) == stamp_ns


def test_gaps_in_the_sample_index_are_counted_per_topic() -> None:
    g = GapCounter(PERIOD_NS)
    for k in [0, 1, 2, 5, 6, 10]:  # 3, 4 and 7, 8, 9 missing: 5 lost
        g.observe("/drive/state", joint_state_cdr(k * PERIOD_NS))
    for k in [0, 1, 2, 3]:
        g.observe("/reference", joint_state_cdr(k * PERIOD_NS))
    assert g.lost == {"/drive/state": 5}
    g.observe("/drive/state", joint_state_cdr(0))  # a restarted drive: a new stream, nothing lost
    g.observe("/drive/state", joint_state_cdr(PERIOD_NS))
    assert g.lost == {"/drive/state": 5}


def test_recorder_reports_missing_samples_in_stats_and_custom_data(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    rec = BagRecorder(bag, "mcap", {}, flush_period_s=0.05, sample_period_ns=PERIOD_NS)
    rec.start()
    sent = [k for k in range(100) if k not in (40, 41, 42, 77)]
    for k in sent:
        assert rec.offer("/drive/state", JOINT_STATE, k * PERIOD_NS, joint_state_cdr(k * PERIOD_NS))
    rec.close()
    assert rec.stats.lost == {"/drive/state": 4}
    assert rec.stats.dropped == 0
    data = read_bag(bag)
    assert data.custom_data["recorder_missing_samples"] == "4"
    assert data.custom_data["recorder_written"] == str(len(sent))


def test_analyze_reports_the_recorders_losses(tmp_path: Path) -> None:
    """`dc-servo analyze` turns the recorder's counters in custom_data into notes, so no loss is silent."""
    from dc_servo_friction.analysis.report import analyze_bags

    bag = tmp_path / "bag"
    rec = BagRecorder(bag, "mcap", {}, flush_period_s=0.05, sample_period_ns=PERIOD_NS)
    rec.start()
    for k in (0, 1, 2, 6, 7):
        for topic in ("/drive/state", "/reference"):
            rec.offer(topic, JOINT_STATE, k * PERIOD_NS, joint_state_cdr(k * PERIOD_NS))
    rec.close()
    (report,), _ = analyze_bags([str(bag)])
    assert any("6 samples missing" in w for w in report.warnings), report.warnings


def test_a_full_queue_drops_and_counts_and_close_writes_everything_queued(tmp_path: Path) -> None:
    """The hand-off queue is bounded: a message beyond queue_size is dropped and counted, never blocks."""
    bag = tmp_path / "bag"
    rec = BagRecorder(bag, "mcap", {}, flush_period_s=0.05, queue_size=5, sample_period_ns=PERIOD_NS)
    # Before start() nothing drains the queue: the sixth and seventh offers find it full.
    results = [rec.offer("/drive/state", JOINT_STATE, k * PERIOD_NS, joint_state_cdr(k * PERIOD_NS)) for k in range(7)]
    assert results == [True] * 5 + [False] * 2
    assert rec.queue_length == 5
    rec.start()
    rec.set_custom_data("note", "after the queue filled")
    rec.close()
    assert rec.stats.dropped == 2
    assert rec.stats.written == {"/drive/state": 5}
    assert rec.queue_length == 0
    data = read_bag(bag)
    assert data.custom_data["recorder_dropped"] == "2"
    assert data.custom_data["note"] == "after the queue filled"
    assert not rec.offer("/drive/state", JOINT_STATE, 0, joint_state_cdr(0))  # closed: dropped, counted
    assert rec.stats.dropped == 3

"""Bags as Jazzy writes them (dc_servo_friction.bag.jazzy): its distribution, the sender's stamp as publish time."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
import yaml
from bag_support import short_run, storage_file

from dc_servo_friction.bag.codec import JointStateCodec, encode_clock, leading_stamp_ns
from dc_servo_friction.bag.jazzy import ROS_DISTRO, jazzy_metadata
from dc_servo_friction.bag.writer import write_result_bag


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    run = short_run("inverse_model", 0.05)
    out = {}
    for storage in ("mcap", "sqlite3"):
        path = tmp_path_factory.mktemp(storage) / "run"
        write_result_bag(run, path, storage=storage)
        out[storage] = path
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_the_metadata_names_jazzy_in_the_yaml_and_in_the_storage_file(bags: dict[str, Path], storage: str) -> None:
    bag = bags[storage]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == ROS_DISTRO == "jazzy"
    file = storage_file(bag)
    if storage == "mcap":
        from mcap.reader import make_reader

        with file.open("rb") as fh:
            records = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
        embedded = records["rosbag2"]["serialized_metadata"]
    else:
        with sqlite3.connect(file) as conn:
            (embedded,) = conn.execute("SELECT metadata FROM metadata").fetchone()
    assert yaml.safe_load(embedded)["ros_distro"] == "jazzy"


def test_mcap_publish_time_is_the_senders_stamp(bags: dict[str, Path]) -> None:
    """Read with Foxglove's reader: every message's publish_time equals the stamp it carries."""
    from mcap.reader import make_reader

    seen = 0
    with storage_file(bags["mcap"]).open("rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            assert message.publish_time == leading_stamp_ns(message.data, -1), channel.topic
            seen += 1
    assert seen > 100


def test_the_leading_stamp_is_read_from_any_contract_message() -> None:
    codec = JointStateCodec()
    for stamp in (0, 1, 999_999_999, 1_797_000_000_123_000_000):
        assert leading_stamp_ns(codec.encode(stamp, 0.1, 0.2, 0.3), -1) == stamp
        assert leading_stamp_ns(encode_clock(stamp), -1) == stamp
    assert leading_stamp_ns(b"\x00\x01\x00\x00", -7) == -7  # too short: the default


def test_only_the_distribution_line_changes() -> None:
    text = "a:\n  ros_distro: rosbags\n  b: ros_distro\n"
    assert jazzy_metadata(text) == "a:\n  ros_distro: jazzy\n  b: ros_distro\n"

"""Bag writer and reader (dc_servo_friction.bag): layout, metadata, exact stamps, independent readers, bad input."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from bag_support import mcap_records, parse_joint_state, short_run, sqlite_records, storage_file

from dc_servo_friction import __version__
from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.bag.codec import JointStateCodec, joint_state, typestore
from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.metadata import SIDECAR
from dc_servo_friction.bag.writer import write_result_bag
from dc_servo_friction.contract import JOINT_TOPICS
from dc_servo_friction.core.engine import RunResult
from dc_servo_friction.core.timing import stamp_ns

#: topic -> (RunResult signal of position, velocity, effort; None = written as 0).
LAYOUT = {
    "/reference": ("reference", "reference_velocity", None),
    "/drive/state": ("theta", "omega", "current"),
    "/drive/command": (None, None, "voltage"),
    "/drive/friction": (None, None, "friction_torque"),
    "/model/state": ("model_theta", "model_omega", "model_current"),
    "/model/command": (None, None, "model_voltage"),
    "/controller/compensation": ("error", None, "u_comp"),
}


@pytest.fixture(scope="module")
def run() -> RunResult:
    return short_run("model_following", 0.5)


@pytest.fixture(scope="module", params=["mcap", "sqlite3"])
def bag(request: pytest.FixtureRequest, run: RunResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp(f"bag_{request.param}") / "run"
    write_result_bag(run, path, storage=request.param)
    return path


def _expected_stamps(run: RunResult) -> list[int]:
    return [stamp_ns(k, run.config.control.dt_s) for k in range(run.signals["t"].size)]


def _independent(bag: Path) -> tuple[dict[str, list], dict[str, str]]:
    file = storage_file(bag)
    return mcap_records(file) if file.suffix == ".mcap" else sqlite_records(file)


def test_codec_matches_typestore_serialisation() -> None:
    codec = JointStateCodec()
    for stamp, p, v, e in [(0, 0.0, 0.0, 0.0), (1_234_567_890_123, 1.5, -2.5e-300, math.inf), (999, -0.0, 1e308, 3)]:
        msg = joint_state(stamp, p, v, e)
        raw = bytes(typestore().serialize_cdr(msg, "sensor_msgs/msg/JointState"))
        assert codec.encode(stamp, p, v, e) == raw
        assert codec.decode(raw) == (stamp, p, v, e)


def test_codec_falls_back_for_other_shapes() -> None:
    store = typestore()
    msg = joint_state(5, 1.0, 2.0, 3.0, frame_id="base")
    msg.velocity = np.array([], dtype=np.float64)
    raw = bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    stamp, p, v, e = JointStateCodec().decode(raw)
    assert (stamp, p, e) == (5, 1.0, 3.0) and math.isnan(v)


def test_independent_reader_sees_layout_counts_stamps_and_values(bag: Path, run: RunResult) -> None:
    records, types = _independent(bag)
    n = run.signals["t"].size
    stamps = _expected_stamps(run)
    assert set(records) == {*LAYOUT, "/clock"}
    assert types["/clock"] == "rosgraph_msgs/msg/Clock"
    for topic, fields in LAYOUT.items():
        assert types[topic] == "sensor_msgs/msg/JointState"
        recs = records[topic]
        assert len(recs) == n, topic
        assert [r.stamp_ns for r in recs] == stamps, topic
        assert [r.log_time_ns for r in recs] == stamps, topic
        assert all(r.name == ["motor"] and r.frame_id == "" for r in recs)
        for field, signal in zip(("position", "velocity", "effort"), fields, strict=True):
            got = np.array([getattr(r, field) for r in recs])
            assert got.shape == (n, 1)
            want = run.signals[signal] if signal else np.zeros(n)
            np.testing.assert_array_equal(got[:, 0], want, err_msg=f"{topic} {signal}")
    assert len(records["/clock"]) == n


def test_stamps_strictly_increasing_and_exact(bag: Path, run: RunResult) -> None:
    data = read_bag(bag)
    assert np.all(np.diff(data.stamp_ns) > 0)
    assert data.stamp_ns.tolist() == _expected_stamps(run)
    np.testing.assert_allclose(data.signals["t"], run.signals["t"], rtol=0, atol=1e-12)


def test_read_bag_round_trips_every_signal_bit_for_bit(bag: Path, run: RunResult) -> None:
    data = read_bag(bag)
    assert not data.truncated and data.warnings == []
    for name in (
        "reference", "reference_velocity", "theta", "omega", "current", "voltage", "u_comp", "error",
        "model_theta", "model_omega", "model_current", "model_voltage", "friction_torque",
    ):  # fmt: skip
        np.testing.assert_array_equal(data.signals[name], run.signals[name], err_msg=name)
    n = run.signals["t"].size
    assert {t: data.counts[t] for t in JOINT_TOPICS} == dict.fromkeys(JOINT_TOPICS, n)
    assert data.counts["clock"] == n and data.counts["diagnostics"] == 0
    assert data.clock_ns.tolist() == _expected_stamps(run)


def test_metadata_holds_what_reproduces_the_run(bag: Path, run: RunResult) -> None:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    custom = meta["custom_data"]
    for key in (
        "format", "writer", "config", "package_version", "git_revision", "timing_mode",
        "compensation_mode", "reference", "gain", "start_time", "period_ns", "stamp_origin_ns",
    ):  # fmt: skip
        assert key in custom, key
    assert json.loads(custom["config"]) == json.loads(json.dumps(run.config.to_values()))
    assert custom["package_version"] == __version__
    assert custom["timing_mode"] == "offline" and custom["writer"] == "simulate"
    assert custom["compensation_mode"] == "model_following"
    assert json.loads(custom["gain"])["kp"] == run.gain.kp
    assert json.loads(custom["reference"])["duration"] == 0.5
    assert json.loads((bag / SIDECAR).read_text()) == custom
    data = read_bag(bag)
    assert data.config() == run.config
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == dict.fromkeys([*LAYOUT, "/clock"], run.signals["t"].size)


def test_existing_output_path_is_refused(bag: Path, run: RunResult) -> None:
    before = sorted(p.name for p in bag.iterdir())
    with pytest.raises(BagError, match="exists already; refusing to overwrite"):
        write_result_bag(run, bag)
    assert sorted(p.name for p in bag.iterdir()) == before


def test_missing_path_and_non_bags_give_one_line_errors(tmp_path: Path) -> None:
    (tmp_path / "file.txt").write_text("hello")
    (tmp_path / "empty").mkdir()
    (tmp_path / "fake").mkdir()
    (tmp_path / "fake" / "fake.mcap").write_bytes(b"not an mcap at all")
    cases = {
        tmp_path / "nope": "no such file or directory",
        tmp_path / "file.txt": "not a bag",
        tmp_path / "empty": "not a bag",
        tmp_path / "fake": "not an MCAP file",
    }
    for path, text in cases.items():
        with pytest.raises(BagError, match=text) as info:
            read_bag(path)
        assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_bag_without_contract_topics_is_refused(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = tmp_path / "other"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=typestore())
        msg = typestore().types["std_msgs/msg/String"](data="hi")
        w.write(conn, 1, typestore().serialize_cdr(msg, "std_msgs/msg/String"))
    with pytest.raises(BagError, match=r"bag without messages on /drive/state \(it has: /chatter\)"):
        read_bag(path)


def test_truncated_mcap_is_refused_then_read_up_to_the_cut(tmp_path: Path, run: RunResult) -> None:
    bag = tmp_path / "cut"
    write_result_bag(run, bag)
    file = storage_file(bag)
    full = read_bag(bag)
    (bag / "metadata.yaml").unlink()
    data = file.read_bytes()
    file.write_bytes(data[: int(len(data) * 0.999)])  # inside the only chunk's message index
    with pytest.raises(BagError, match="truncated bag") as info:
        read_bag(bag)
    assert "\n" not in str(info.value)
    part = read_bag(bag, allow_truncated=True)
    assert part.truncated and part.warnings and part.config() == run.config
    assert part.counts["drive/state"] == full.counts["drive/state"]
    np.testing.assert_array_equal(part.signals["theta"], full.signals["theta"])


def test_sqlite3_bag_without_metadata_reads_as_truncated(tmp_path: Path, run: RunResult) -> None:
    bag = tmp_path / "db"
    write_result_bag(run, bag, storage="sqlite3")
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="truncated bag"):
        read_bag(bag)
    part = read_bag(bag, allow_truncated=True)
    np.testing.assert_array_equal(part.signals["voltage"], run.signals["voltage"])


def test_bare_storage_file_and_hand_parser_agree(tmp_path: Path, run: RunResult) -> None:
    bag = tmp_path / "db"
    write_result_bag(run, bag, storage="sqlite3")
    data = read_bag(storage_file(bag))
    np.testing.assert_array_equal(data.signals["omega"], run.signals["omega"])
    raw = JointStateCodec().encode(42, 1.0, 2.0, 3.0)
    rec = parse_joint_state(raw)
    assert (rec.stamp_ns, rec.position, rec.velocity, rec.effort) == (42, [1.0], [2.0], [3.0])


def test_missing_messages_become_nan(tmp_path: Path, run: RunResult) -> None:
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    src = tmp_path / "src"
    write_result_bag(run, src)
    dst = tmp_path / "holes"
    with Reader(src) as reader, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=typestore()) for c in reader.connections}
        skipped = 0
        for conn, ts, raw in reader.messages():
            if conn.topic == "/drive/command" and skipped < 3 and ts > 0:
                skipped += 1
                continue
            writer.write(conns[conn.topic], ts, raw)
    data = read_bag(dst)
    assert data.config() is None  # no custom_data copied
    assert int(np.isnan(data.signals["voltage"]).sum()) == 3
    assert np.isfinite(data.signals["theta"]).all()


def test_copy_of_a_bag_reads_the_same(tmp_path: Path, bag: Path) -> None:
    dst = tmp_path / "copy"
    shutil.copytree(bag, dst)
    a, b = read_bag(bag), read_bag(dst)
    assert a.stamp_ns.tolist() == b.stamp_ns.tolist() and a.custom_data == b.custom_data

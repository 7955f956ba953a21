"""The recorder node: synthetic contract publishers -> SIGINT (complete bag) / SIGKILL (bounded loss).

The publisher is an in-test node in its own rclpy Context on a domain of its own; the recorder is a
subprocess on that domain. Waits are on explicit conditions with timeouts; processes are stopped
with SIGINT and their exit codes asserted.
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from bag_support import mcap_records, sqlite_records, start_process, stop_process, storage_file, synthetic_value

from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.contract import JOINT_TOPICS
from dc_servo_friction.rosenv import private_domain_id as fresh_domain
from dc_servo_friction.system import Probe as RosProbe
from dc_servo_friction.system import joint_state_msg

RECORDER = "dc_servo_friction.nodes.recorder"
SAMPLES = 400
PERIOD_NS = 1_000_000


@pytest.fixture
def domain() -> int:
    return fresh_domain()


@pytest.fixture
def probe(domain: int) -> Iterator[RosProbe]:
    p = RosProbe(domain)
    yield p
    p.close()


def _recorder(path: Path, domain: int, tmp: Path, *extra: str) -> object:
    args = [RECORDER, "--ros-args", "-p", f"recorder.output:={path}", "-p", "timing.diagnostics_period:=0.2", *extra]
    return start_process(args, domain, tmp, "recorder")


def _diag_array(stamp_ns: int, k: int) -> object:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    st = DiagnosticStatus(level=bytes([0]), name="/drive", message="ok")
    st.values = [KeyValue(key="achieved_rate_hz", value="999.5"), KeyValue(key="step_p99_us", value=str(10 + k))]
    arr = DiagnosticArray(status=[st])
    arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return arr


def _publish_sample(pubs: dict[str, object], k: int, clock: object) -> None:
    stamp = k * PERIOD_NS
    for i, topic in enumerate(JOINT_TOPICS):
        pubs[topic].publish(joint_state_msg(stamp, *synthetic_value(i, k)))  # type: ignore[attr-defined]
    clock.clock.sec, clock.clock.nanosec = divmod(stamp, 1_000_000_000)  # type: ignore[attr-defined]
    pubs["clock"].publish(clock)  # type: ignore[attr-defined]


def _wait_matched(probe: RosProbe, pubs: dict[str, object], timeout: float = 30.0) -> None:
    probe.wait_for(
        lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()),  # type: ignore[attr-defined]
        timeout,
        "the recorder to subscribe to every contract topic",
    )


def _recorder_counts(box: list[object]) -> dict[str, int]:
    out: dict[str, int] = {}
    for arr in box:
        for st in arr.status:  # type: ignore[attr-defined]
            if st.name.endswith("/recorder"):
                for kv in st.values:
                    if kv.key.startswith("received /"):
                        out[kv.key[len("received ") :]] = int(kv.value)
    return out


def _recorder_statuses(box: list[object]) -> int:
    return sum(st.name.endswith("/recorder") for arr in box for st in arr.status)  # type: ignore[attr-defined]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigint_gives_a_complete_bag(storage: str, domain: int, probe: RosProbe, tmp_path: Path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock

    bag = tmp_path / "bag"
    extra = ("-p", f"recorder.storage:={storage}", "-p", "recorder.discovery_period:=0.2")
    proc = _recorder(bag, domain, tmp_path, *extra)
    try:
        pubs = probe.contract_publishers()
        diags = probe.subscribe("diagnostics", DiagnosticArray, depth=100)
        _wait_matched(probe, pubs)
        clock = Clock()
        for k in range(SAMPLES):
            _publish_sample(pubs, k, clock)
            if k % 100 == 0:
                pubs["diagnostics"].publish(_diag_array(k * PERIOD_NS, k))
        want = {f"/{t}": SAMPLES for t in JOINT_TOPICS} | {"/clock": SAMPLES}
        probe.wait_for(
            lambda: all(_recorder_counts(diags).get(t, 0) >= n for t, n in want.items()),
            30.0,
            "the recorder to report every message received",
        )
        # One more status of the recorder after that: its own earlier status has reached its own
        # subscription (and the bag) by then, however loaded the machine is.
        n_status = _recorder_statuses(diags)
        probe.wait_for(lambda: _recorder_statuses(diags) > n_status, 30.0, "one more recorder status")
        if storage == "mcap":  # the parameter fetch is storage independent: checked once
            probe.wait_for(lambda: (bag / "custom_data.json").is_file() and "/probe" in
                           json.loads(json.loads((bag / "custom_data.json").read_text()).get("node_parameters", "{}")),
                           15.0, "the probe's parameters in the sidecar")  # fmt: skip
    finally:
        if storage == "sqlite3":  # SIGTERM closes the bag as SIGINT does
            proc.send_signal(signal.SIGTERM)  # type: ignore[attr-defined]
            try:
                code = proc.wait(timeout=20)  # type: ignore[attr-defined]
            except subprocess.TimeoutExpired:
                code = stop_process(proc)
        else:
            code = stop_process(proc)
    assert code == 0, (tmp_path / "recorder.err").read_text()
    assert (bag / "metadata.yaml").is_file()
    data = read_bag(bag)
    assert not data.truncated and data.storage == storage
    for topic in JOINT_TOPICS:
        assert data.counts[topic] == SAMPLES, topic
    assert data.counts["clock"] == SAMPLES
    assert data.stamp_ns.tolist() == [k * PERIOD_NS for k in range(SAMPLES)]
    ks = np.arange(SAMPLES)
    np.testing.assert_array_equal(data.signals["theta"], 1 + ks * 1e-3)  # drive/state = topic index 1
    np.testing.assert_array_equal(data.signals["voltage"], 500.0 + ks)  # drive/command = index 5, effort
    drive_diag = [d for d in data.diagnostics if d.name == "/drive"]
    assert len(drive_diag) == SAMPLES // 100 and drive_diag[0].values["achieved_rate_hz"] == "999.5"
    assert any(d.name.endswith("/recorder") for d in data.diagnostics)
    qos = data.topics["/drive/state"].offered_qos
    # Discovery carries reliability and durability, not history/depth (rosbag2 records the same).
    assert qos and qos[0]["reliability"] == "reliable" and qos[0]["durability"] == "volatile"
    custom = data.custom_data
    assert custom["writer"] == "recorder" and custom["timing_mode"] == "realtime"
    for key in ("config", "package_version", "git_revision", "compensation_mode", "reference", "gain", "start_time"):
        assert key in custom, key
    params = json.loads(custom["node_parameters"])
    assert "/recorder" in params and ("/probe" in params or storage != "mcap")
    assert params["/recorder"]["recorder.storage"] == storage
    assert custom["recorder_dropped"] == "0"
    # The independent reader agrees on counts and stamps.
    recs, _ = mcap_records(storage_file(bag)) if storage == "mcap" else sqlite_records(storage_file(bag))
    assert [r.stamp_ns for r in recs["/drive/command"]] == data.stamp_ns.tolist()
    assert [r.effort[0] for r in recs["/drive/command"]] == (500.0 + ks).tolist()


def test_sigkill_loses_at_most_the_last_flush_period(domain: int, probe: RosProbe, tmp_path: Path) -> None:
    from rosgraph_msgs.msg import Clock

    flush_s = 0.1
    bag = tmp_path / "bag"
    proc = _recorder(bag, domain, tmp_path, "-p", f"recorder.flush_period:={flush_s}")
    pubs = probe.contract_publishers()
    _wait_matched(probe, pubs)
    clock = Clock()
    published_at: list[float] = []
    start = time.monotonic()
    k = 0
    kill_at = start + 1.5
    while True:
        now = time.monotonic()
        # Kill only once a flush has reached the file: on a loaded machine the first flush can come late,
        # and a kill before it would test nothing but an empty file.
        mcap_file = bag / "bag.mcap"
        flushed = mcap_file.is_file() and mcap_file.stat().st_size > 4096
        if now >= kill_at and (flushed or now >= start + 30.0):
            break
        target = start + k * 1e-3  # 1 kHz pacing of the synthetic loop
        if now < target:
            probe.executor.spin_once(timeout_sec=target - now)
            continue
        _publish_sample(pubs, k, clock)
        published_at.append(time.monotonic())
        k += 1
    t_kill = time.monotonic()
    proc.send_signal(signal.SIGKILL)  # type: ignore[attr-defined]
    assert proc.wait(timeout=10) == -signal.SIGKILL  # type: ignore[attr-defined]
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(Exception, match="truncated bag"):
        read_bag(bag)
    data = read_bag(bag, allow_truncated=True)
    assert data.truncated and data.config() is not None  # the sidecar kept the configuration
    n = data.counts["drive/state"]
    assert data.stamp_ns.tolist() == [j * PERIOD_NS for j in range(n)]  # contiguous from sample 0
    last_recorded = published_at[n - 1]
    lost_ms = (t_kill - last_recorded) * 1e3
    lost_samples = len(published_at) - n
    print(f"SIGKILL: published {len(published_at)} samples, recovered {n}; lost {lost_samples} = {lost_ms:.0f} ms")
    # Bound: one flush period plus the time messages spend in DDS and the queue (noisy 2-core CI: generous).
    assert lost_ms <= flush_s * 1e3 + 400.0
    assert n > 0.5 * len(published_at)
    # The mcap package's stream reader reads the same messages, up to its EndOfFile at the cut.
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    topics: dict[int, str] = {}
    seen = 0
    with storage_file(bag).open("rb") as f, contextlib.suppress(EndOfFile):
        for record in StreamReader(f, emit_chunks=False).records:
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message):
                seen += topics[record.channel_id] == "/drive/state"
    assert seen == n


def test_existing_output_path_is_refused(domain: int, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "keep.txt").write_text("precious")
    proc = _recorder(bag, domain, tmp_path)
    assert proc.wait(timeout=30) == 2  # type: ignore[attr-defined]
    err = (tmp_path / "recorder.err").read_text()
    assert "exists already; refusing to overwrite" in err and "Traceback" not in err
    assert sorted(p.name for p in bag.iterdir()) == ["keep.txt"]

"""`dc-servo replay`: offline bags of every mode replay to 1e-9 V; a changed command is found."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bag_support import short_run

from dc_servo_friction.analysis.replay import replay
from dc_servo_friction.bag.align import read_bag
from dc_servo_friction.bag.codec import JointStateCodec, typestore
from dc_servo_friction.bag.writer import write_result_bag
from dc_servo_friction.cli.main import main
from dc_servo_friction.core.controller import MODES


@pytest.mark.parametrize("mode", MODES)
def test_offline_bag_replays_exactly(mode: str, tmp_path: Path, capsys) -> None:
    bag = write_result_bag(short_run(mode, 0.2), tmp_path / mode)
    assert main(["replay", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "replayed 201 commands" in out and "0 samples without a command" in out
    assert "max |Δu| = 0.000e+00 V (tolerance 1.0e-09 V)" in out


def test_changed_command_is_reported_with_its_sample(tmp_path: Path, capsys) -> None:
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    src = write_result_bag(short_run("inverse_model", 0.3), tmp_path / "src")
    dst = tmp_path / "tampered"
    codec = JointStateCodec()
    with Reader(src) as reader, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=typestore()) for c in reader.connections}
        for key, value in read_bag(src).custom_data.items():
            writer.set_custom_data(key, value)
        k = 0
        for conn, ts, raw in reader.messages():
            data = raw
            if conn.topic == "/drive/command":
                if k == 120:
                    stamp, p, v, e = codec.decode(raw)
                    data = codec.encode(stamp, p, v, e + 1e-6)
                k += 1
            writer.write(conns[conn.topic], ts, data)
    assert main(["replay", str(dst)]) == 1
    out = capsys.readouterr().out
    assert "first difference at sample 120" in out
    assert main(["replay", str(dst), "--tolerance", "1e-5"]) == 0
    capsys.readouterr()


def test_realtime_hold_semantics_skip_unanswered_samples(tmp_path: Path) -> None:
    bag = write_result_bag(short_run("none", 0.3), tmp_path / "b")
    data = read_bag(bag)
    # A real-time controller that missed samples 50..52 answered none of them: the controller of
    # mode "none" is a pure filter of the error, so skipping those steps changes later commands;
    # replay must skip exactly the unanswered samples and still compare the rest.
    data.signals["voltage"] = data.signals["voltage"].copy()
    data.signals["voltage"][50:53] = np.nan
    data.signals["reference"] = data.signals["reference"].copy()
    data.signals["reference"][200] = np.nan  # held from sample 199
    result = replay(data)
    assert result.skipped == 3 and result.held == 1 and result.compared == 298
    assert result.first_diff_index == 53  # the filter state differs from there on

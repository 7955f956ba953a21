"""Helpers of the bag tests: short offline runs, and bag readers independent of our own.

The independent readers never use :mod:`dc_servo_friction.bag`: MCAP files are read with
the ``mcap`` package and decoded with ``mcap_ros2``; sqlite3 files are read with plain ``sqlite3``
and their CDR is parsed by hand here (:func:`parse_joint_state`), field by field with CDR alignment.
"""

from __future__ import annotations

import sqlite3
import struct
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dc_servo_friction.core.engine import RunResult, simulate
from dc_servo_friction.core.params import Config
from dc_servo_friction.rosenv import ros_env
from dc_servo_friction.system.process import NodeProcess


def short_run(mode: str = "inverse_model", duration_s: float = 0.5, **values: Any) -> RunResult:
    """An offline run of the paper reference cut to ``duration_s``."""
    cfg = Config.from_values({"reference.duration": duration_s, "compensation.mode": mode, **values})
    return simulate(cfg)


@dataclass(frozen=True)
class JointStateRecord:
    """A JointState decoded by an independent reader."""

    log_time_ns: int
    stamp_ns: int
    frame_id: str
    name: list[str]
    position: list[float]
    velocity: list[float]
    effort: list[float]


def mcap_records(path: Path) -> tuple[dict[str, list[Any]], dict[str, str]]:
    """Decode every message of an MCAP file with ``mcap`` + ``mcap_ros2``.

    Returns:
        topic -> list of JointStateRecord (JointState topics) or (log_time, decoded) tuples, and
        topic -> schema name.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[Any]] = {}
    types: dict[str, str] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            types[channel.topic] = schema.name
            if schema.name == "sensor_msgs/msg/JointState":
                s = decoded.header.stamp
                rec: Any = JointStateRecord(
                    message.log_time,
                    s.sec * 1_000_000_000 + s.nanosec,
                    decoded.header.frame_id,
                    list(decoded.name),
                    list(decoded.position),
                    list(decoded.velocity),
                    list(decoded.effort),
                )
            else:
                rec = (message.log_time, decoded)
            out.setdefault(channel.topic, []).append(rec)
    return out, types


def mcap_times(path: Path) -> dict[str, Any]:
    """Per topic of an MCAP file, with Foxglove's ``mcap`` reader: arrays of log time, publish time and stamp [ns].

    The stamp is the message's header stamp (``/drive/epoch``: the time it carries), decoded by
    ``mcap_ros2``. Returns ``{topic: {"log": ..., "publish": ..., "stamp": ...}}`` of int64 arrays.
    """
    import numpy as np
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rows: dict[str, list[tuple[int, int, int]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            t = getattr(decoded, "header", None)
            t = t.stamp if t is not None else getattr(decoded, "clock", decoded)
            stamp = t.sec * 1_000_000_000 + t.nanosec
            rows.setdefault(channel.topic, []).append((message.log_time, message.publish_time, stamp))
    return {
        topic: dict(zip(("log", "publish", "stamp"), np.array(r, dtype=np.int64).T, strict=True))
        for topic, r in rows.items()
    }


class _Cdr:
    """Little-endian CDR reader with alignment relative to the end of the 4-byte encapsulation header."""

    def __init__(self, data: bytes) -> None:
        assert data[:4] == b"\x00\x01\x00\x00", "expected CDR little endian"
        self.buf = data[4:]
        self.pos = 0

    def _take(self, fmt: str, size: int) -> Any:
        self.pos += (-self.pos) % size
        (value,) = struct.unpack_from("<" + fmt, self.buf, self.pos)
        self.pos += size
        return value

    def u32(self) -> int:
        return int(self._take("I", 4))

    def i32(self) -> int:
        return int(self._take("i", 4))

    def f64(self) -> float:
        return float(self._take("d", 8))

    def string(self) -> str:
        n = self.u32()
        raw = self.buf[self.pos : self.pos + n]
        self.pos += n
        return raw[:-1].decode("utf-8")


def parse_joint_state(data: bytes, log_time_ns: int = 0) -> JointStateRecord:
    """Parse sensor_msgs/msg/JointState CDR by hand."""
    r = _Cdr(data)
    sec, nsec = r.i32(), r.u32()
    frame = r.string()
    names = [r.string() for _ in range(r.u32())]
    arrays = [[r.f64() for _ in range(r.u32())] for _ in range(3)]
    return JointStateRecord(log_time_ns, sec * 1_000_000_000 + nsec, frame, names, *arrays)


def sqlite_records(path: Path) -> tuple[dict[str, list[JointStateRecord | tuple[int, bytes]]], dict[str, str]]:
    """Read a rosbag2 .db3 with plain sqlite3; JointState messages parsed by :func:`parse_joint_state`."""
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        topics = {int(i): (str(n), str(t)) for i, n, t in conn.execute("SELECT id, name, type FROM topics")}
        out: dict[str, list[JointStateRecord | tuple[int, bytes]]] = {}
        for tid, ts, data in conn.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id"):
            name, msgtype = topics[int(tid)]
            rec: JointStateRecord | tuple[int, bytes]
            if msgtype == "sensor_msgs/msg/JointState":
                rec = parse_joint_state(bytes(data), int(ts))
            else:
                rec = (int(ts), bytes(data))
            out.setdefault(name, []).append(rec)
    finally:
        conn.close()
    return out, {n: t for n, t in topics.values()}


def storage_file(bag: Path) -> Path:
    """The one storage file of a bag directory."""
    files = sorted(bag.glob("*.mcap")) + sorted(bag.glob("*.db3"))
    assert len(files) == 1, files
    return files[0]


# ---------------------------------------------------------------------------------------------
# ROS helpers: a process of the package on a test's domain (the probe is dc_servo_friction.system.Probe)


def start_process(args: list[str], domain: int, log_dir: Path, name: str) -> NodeProcess:
    """Start ``python -m <args>`` on ``domain`` (loopback only); stdout/stderr into ``log_dir/<name>.out|.err``."""
    env = ros_env(domain_id=domain, force_localhost=True)
    env["PYTHONUNBUFFERED"] = "1"
    cmd = [sys.executable, "-m", *args]
    return NodeProcess(name, cmd, env, log_dir / f"{name}.out", err_log=log_dir / f"{name}.err")


def stop_process(proc: NodeProcess, timeout: float = 20.0) -> int:
    """SIGINT, then wait; SIGKILL on timeout (the test then fails on the code)."""
    return proc.stop(timeout=timeout)


def synthetic_value(topic_index: int, k: int) -> tuple[float, float, float]:
    """Distinct, checkable values for sample k of the topic with index ``topic_index``."""
    return (topic_index + k * 1e-3, -k * 1e-4, topic_index * 100.0 + k)

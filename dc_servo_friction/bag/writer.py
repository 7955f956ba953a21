"""Writing bags: a rosbag2 version 9 writer on a new path, and offline runs in the recorder's layout (no rclpy).

The recorder's writer thread (:mod:`.recording`) uses :func:`open_writer`, :func:`add_contract_connection`
and :func:`flush_writer`; :func:`write_result_bag` writes a whole offline-engine run.
"""

from __future__ import annotations

import contextlib
import math
import sqlite3
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dc_servo_friction.bag.codec import JointStateCodec, encode_clock, typestore
from dc_servo_friction.bag.errors import BagError, os_text
from dc_servo_friction.bag.metadata import custom_data_for, write_sidecar
from dc_servo_friction.contract import CLOCK, JOINT_TOPICS, TOPIC_BY_NAME
from dc_servo_friction.core.names import STORAGES
from dc_servo_friction.core.timing import stamp_ns

if TYPE_CHECKING:
    from rosbags.interfaces import Connection, Qos
    from rosbags.rosbag2 import Writer

    from dc_servo_friction.core.engine import RunResult


def check_output_path(path: Path) -> None:
    """Refuse an existing output path (bags are never overwritten).

    Raises:
        BagError: The path exists, or its parent is missing.
    """
    if path.exists() or path.is_symlink():
        msg = f"{path}: output path exists already; refusing to overwrite it (choose a new path)"
        raise BagError(msg)
    if not path.parent.is_dir():
        msg = f"{path}: parent directory {path.parent} does not exist"
        raise BagError(msg)


def open_writer(path: str | Path, storage: str = "mcap") -> Writer:
    """Create and open a rosbag2 version 9 writer at a new path (:class:`~dc_servo_friction.bag.jazzy.JazzyWriter`).

    Args:
        path: Bag directory to create (must not exist).
        storage: ``mcap`` (default) or ``sqlite3``.

    Raises:
        BagError: Existing path, unknown storage or an OS error.
    """
    from rosbags.rosbag2 import StoragePlugin, WriterError

    from dc_servo_friction.bag.jazzy import JazzyWriter

    bag = Path(path)
    if storage not in STORAGES:
        msg = f"storage {storage!r} is not supported: expected one of {', '.join(STORAGES)}"
        raise BagError(msg)
    check_output_path(bag)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = JazzyWriter(bag, version=9, storage_plugin=plugin)
    try:
        writer.open()
    except (WriterError, OSError, sqlite3.Error) as exc:
        msg = f"{bag}: cannot create bag: {os_text(exc)}"
        raise BagError(msg) from None
    return writer


def add_contract_connection(
    writer: Writer,
    topic: str,
    msgtype: str,
    offered_qos_profiles: Sequence[Qos] = (),
) -> Connection:
    """Add a connection whose type definition comes from the Jazzy typestore.

    Args:
        writer: Open writer.
        topic: Absolute topic name, e.g. ``/drive/state``.
        msgtype: ``pkg/msg/Name``.
        offered_qos_profiles: Publishers' QoS, recorded in the bag.
    """
    return writer.add_connection(topic, msgtype, typestore=typestore(), offered_qos_profiles=offered_qos_profiles)


def flush_writer(writer: Writer) -> None:
    """Make everything written so far durable against a crash of this process.

    MCAP: closes the pending chunk (schemas and channels live in the first chunk) and flushes
    the file to the OS. sqlite3: commits the open transaction. This uses the rosbags storage
    objects (``writer.storage``), which are stable in rosbags 0.11 but not a documented API.
    """
    storage = writer.storage
    if storage is None:
        return
    close_chunk = getattr(storage, "close_chunk", None)
    if close_chunk is not None:
        chunk = getattr(storage, "chunk", None)
        if chunk is not None and chunk.bio.tell():
            close_chunk()
        bio = getattr(storage, "bio", None)
        if bio is not None:
            bio.flush()
        return
    conn = getattr(storage, "conn", None)
    if conn is not None:
        conn.commit()


def write_result_bag(
    result: RunResult,
    path: str | Path,
    storage: str = "mcap",
    progress: Callable[[float], None] | None = None,
) -> Path:
    """Write an offline-engine run as a bag in the recorder's layout.

    One message per sample on every JointState topic of the contract and on ``/clock``, stamped
    t_k = round(k dt 1e9) ns; log time = stamp. No ``diagnostics`` (the engine has no loop timing).

    Args:
        result: Run of :func:`dc_servo_friction.core.engine.simulate`.
        path: New bag directory (refused if it exists).
        storage: ``mcap`` (default) or ``sqlite3``.
        progress: Called with the completed fraction (0..1) about ten times.

    Returns:
        The bag directory.

    Raises:
        BagError: Existing path, unknown storage, or a write error (disk full, ...).
    """
    bag = Path(path)
    cfg = result.config
    sig = result.signals
    start_time = result.meta.get("start_time")
    custom = custom_data_for(
        cfg,
        writer="simulate",
        timing_mode="offline",
        gain=result.gain,
        start_time=start_time if isinstance(start_time, str) else None,
    )
    dt_s = cfg.control.dt_s
    n = int(sig["t"].size)
    codec = JointStateCodec()
    nan = np.full(n, math.nan)

    def col(name: str) -> list[float]:
        values: list[float] = np.asarray(sig.get(name, nan), dtype=float).tolist()
        return values

    fields = {
        "reference": ("reference", "reference_velocity", None),
        "drive/state": ("theta", "omega", "current"),
        "model/state": ("model_theta", "model_omega", "model_current"),
        "model/command": (None, None, "model_voltage"),
        "controller/compensation": ("error", None, "u_comp"),
        "drive/command": (None, None, "voltage"),
        "drive/friction": (None, None, "friction_torque"),
    }
    columns = {topic: tuple(col(name) if name else None for name in names) for topic, names in fields.items()}
    writer = open_writer(bag, storage)
    try:
        write_sidecar(bag, custom)
        for key, value in custom.items():
            writer.set_custom_data(key, value)
        conns = {name: add_contract_connection(writer, "/" + name, TOPIC_BY_NAME[name].type) for name in JOINT_TOPICS}
        clock = add_contract_connection(writer, "/clock", CLOCK)
        order = [(conns[name], columns[name]) for name in JOINT_TOPICS]
        every = max(1, n // 10)
        write = writer.write
        encode = codec.encode
        for k in range(n):
            stamp = stamp_ns(k, dt_s)
            for conn, (p, v, e) in order:
                write(conn, stamp, encode(stamp, p[k] if p else 0.0, v[k] if v else 0.0, e[k] if e else 0.0))
            write(clock, stamp, encode_clock(stamp))
            if progress is not None and (k + 1) % every == 0:
                progress((k + 1) / n)
        writer.close()
    except (OSError, sqlite3.Error) as exc:
        with contextlib.suppress(Exception):
            writer.close()
        msg = f"{bag}: cannot write bag: {os_text(exc)}"
        raise BagError(msg) from None
    except BaseException:
        with contextlib.suppress(Exception):
            writer.abort()
        raise
    return bag

"""Bags: the single record of an experiment (rosbag2 version 9, MCAP or sqlite3; no rclpy).

Writes the offline engine's :class:`~dc_servo_friction.core.engine.RunResult` in exactly the layout
the ROS recorder writes, and reads either back into aligned arrays named like
:data:`dc_servo_friction.core.engine.SIGNALS`.

Layout (topic names as in :mod:`dc_servo_friction.contract`, absolute in the bag, optionally under
a namespace such as ``/axis1``). Every JointState names one joint, ``motor``, and its
``header.stamp`` is the sample time t_k it belongs to:

=========================== ============================================================
topic                       fields
=========================== ============================================================
``reference``               position = theta_ref [rad], velocity = omega_ref [rad/s]
``drive/state``             position = theta [rad], velocity = omega [rad/s], effort = i_A [A]
``drive/command``           effort = u_A [V] (the sample it answers)
``drive/friction``          effort = F [N*m], mean over the period from the stamp
``model/state``             position = theta_0 [rad], velocity = omega_0 [rad/s], effort = i_A0 [A]
``model/command``           effort = u_A0 [V]
``controller/compensation`` effort = u_comp [V], position = tracking error [rad]
``diagnostics``             DiagnosticArray, key/value pairs per node (ROS runs only)
``clock``                   rosgraph_msgs/Clock = t_k (offline and lock-step runs)
=========================== ============================================================

Stamps are integer nanoseconds, t_k = round(k * dt * 1e9) (:func:`dc_servo_friction.core.timing.stamp_ns`,
the rule the drive node stamps with), so sample times round-trip exactly. Offline bags and ROS
runs both start at t_0 = 0; in an offline bag the log time of each message equals its stamp, in a
recorder bag it is the wall-clock receive time.

The bag metadata ``custom_data`` (string values; JSON where structured) holds what is needed to
reproduce the run; the same dict is also written at the start of the recording to
``custom_data.json`` in the bag directory, so a recording killed before its metadata was written
still knows its configuration:

* ``format``: ``dc_servo_friction/1``;
* ``writer``: ``simulate`` (offline engine) or ``recorder`` (ROS recorder node);
* ``config``: JSON object of every parameter, dotted keys (:meth:`Config.to_values`);
* ``package_version``, ``git_revision`` (``unknown`` outside a git checkout);
* ``timing_mode``: ``offline``, ``lockstep`` or ``realtime``;
* ``compensation_mode``, ``reference`` (JSON of the reference.* group);
* ``gain``: JSON of the Kp decision (kp, requested, limit [V/rad], clamped, margins);
* ``start_time``: wall-clock start, ISO 8601 UTC;
* ``period_ns``: sample period dt [ns] (a float: 1/3 ms is no whole number of ns);
* ``stamp_origin_ns``: stamp of sample 0 [ns] (0);
* ``node_parameters``: JSON ``{node: {parameter: value}}`` (recorder, when known).

MCAP is the default storage: the rosbags sqlite3 writer commits only in ``close()``, so a crash
loses the whole run unless the writer is flushed (:func:`flush_writer`, which the recorder calls
periodically). Errors are :class:`BagError` with a one-line message naming the path.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import functools
import json
import math
import sqlite3
import struct
import subprocess
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dc_servo_friction import __version__
from dc_servo_friction.contract import JOINT_NAME, JOINT_STATE, TOPIC_BY_NAME
from dc_servo_friction.core.names import STORAGES
from dc_servo_friction.core.timing import stamp_ns

if TYPE_CHECKING:
    from rosbags.interfaces import Connection, Qos
    from rosbags.rosbag2 import Writer
    from rosbags.typesys.store import Typestore

    from dc_servo_friction.core.engine import RunResult
    from dc_servo_friction.core.params import Config
    from dc_servo_friction.core.schedule import GainDecision

#: Storage plugins we write and read.
#: Value of the ``format`` custom_data key.
FORMAT = "dc_servo_friction/1"
#: Name of the copy of custom_data written when the recording starts.
SIDECAR = "custom_data.json"
CLOCK = "rosgraph_msgs/msg/Clock"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"

#: Aligned signal -> (contract topic, JointState field). Names as in core.engine.SIGNALS.
SIGNAL_SOURCES: dict[str, tuple[str, str]] = {
    "reference": ("reference", "position"),
    "reference_velocity": ("reference", "velocity"),
    "theta": ("drive/state", "position"),
    "omega": ("drive/state", "velocity"),
    "current": ("drive/state", "effort"),
    "voltage": ("drive/command", "effort"),
    "u_comp": ("controller/compensation", "effort"),
    "error": ("controller/compensation", "position"),
    "model_theta": ("model/state", "position"),
    "model_omega": ("model/state", "velocity"),
    "model_current": ("model/state", "effort"),
    "model_voltage": ("model/command", "effort"),
    "friction_torque": ("drive/friction", "effort"),
}
#: JointState topics of the contract, in the order the offline writer writes one sample.
JOINT_TOPICS: tuple[str, ...] = (
    "reference",
    "drive/state",
    "model/state",
    "model/command",
    "controller/compensation",
    "drive/command",
    "drive/friction",
)
_FIELDS = ("position", "velocity", "effort")


class BagError(Exception):
    """A bag cannot be written or read; the message is one line and names the path."""


# --------------------------------------------------------------------------------------------
# time and context


def split_ns(stamp_ns: int) -> tuple[int, int]:
    """Split a stamp [ns] into ROS ``(sec, nanosec)``."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return sec, nanosec


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The ROS 2 Jazzy typestore (never ``Stores.LATEST``, which is a later distribution)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@functools.lru_cache(maxsize=1)
def git_revision() -> str:
    """Git commit of the package source (``-dirty`` if tracked files changed), or ``unknown``."""
    where = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    rev = head.stdout.strip()
    return rev + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")


def utc_now_iso() -> str:
    """Current wall-clock time, ISO 8601 UTC with microseconds."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="microseconds")


def gain_json(gain: GainDecision) -> str:
    """JSON of a Kp decision: kp, requested, limit [V/rad], clamped and the margins."""
    return json.dumps(
        {
            "kp": gain.kp,
            "requested": gain.requested,
            "limit": gain.limit,
            "clamped": gain.clamped,
            "margins": asdict(gain.margins),
        }
    )


def custom_data_for(
    config: Config,
    *,
    writer: str,
    timing_mode: str,
    gain: GainDecision | None = None,
    start_time: str | None = None,
    stamp_origin_ns: int = 0,
    node_parameters: Mapping[str, Mapping[str, object]] | None = None,
) -> dict[str, str]:
    """Build the ``custom_data`` of a bag (see the module docstring for the keys).

    Args:
        config: The run's configuration.
        writer: ``simulate`` or ``recorder``.
        timing_mode: ``offline``, ``lockstep`` or ``realtime``.
        gain: Kp decision (default: scheduled from ``config`` by the engine's rule).
        start_time: Wall-clock start, ISO 8601 (default: now).
        stamp_origin_ns: Stamp of sample 0 [ns].
        node_parameters: Parameters of every node, when known.
    """
    if gain is None:
        from dc_servo_friction.core.engine import gain_for

        gain = gain_for(config)
    values = config.to_values()
    data = {
        "format": FORMAT,
        "writer": writer,
        "config": json.dumps(values, sort_keys=True),
        "package_version": __version__,
        "git_revision": git_revision(),
        "timing_mode": timing_mode,
        "compensation_mode": config.compensation.mode,
        "reference": json.dumps({k.partition(".")[2]: v for k, v in values.items() if k.startswith("reference.")}),
        "gain": gain_json(gain),
        "start_time": start_time or utc_now_iso(),
        "period_ns": repr(config.control.dt_s * 1.0e9),
        "stamp_origin_ns": str(int(stamp_origin_ns)),
    }
    if node_parameters is not None:
        data["node_parameters"] = json.dumps(node_parameters, sort_keys=True, default=str)
    return data


# --------------------------------------------------------------------------------------------
# fast codecs for the contract's fixed-shape messages


class JointStateCodec:
    """Serialises and parses one-joint JointState CDR with precomputed offsets.

    The layout is taken from the typestore's own serialisation of a template message (name
    ``motor``, empty frame_id, one value per array), so both agree byte for byte; messages of any
    other shape fall back to the typestore.
    """

    def __init__(self, joint: str = JOINT_NAME, frame_id: str = "") -> None:
        """Serialise the template and locate its stamp and value fields."""
        store = typestore()
        marks = (1.0e-301, 2.0e-301, 3.0e-301)
        raw = bytes(store.serialize_cdr(joint_state(0, *marks, joint=joint, frame_id=frame_id), JOINT_STATE))
        self.template = raw
        self.offsets = tuple(raw.index(struct.pack("<d", m)) for m in marks)
        self.size = len(raw)
        # Bytes that must match for the fast path: everything except stamp and values.
        self._mask = bytearray(raw)
        for off in (4, 8):
            self._mask[off : off + 4] = b"\0\0\0\0"
        for off in self.offsets:
            self._mask[off : off + 8] = b"\0" * 8
        self._mask_bytes = bytes(self._mask)

    def encode(self, stamp_ns: int, position: float, velocity: float, effort: float) -> bytes:
        """CDR bytes of a JointState at ``stamp_ns`` [ns] with one value per field."""
        buf = bytearray(self.template)
        sec, nsec = split_ns(stamp_ns)
        struct.pack_into("<iI", buf, 4, sec, nsec)
        p, v, e = self.offsets
        struct.pack_into("<d", buf, p, position)
        struct.pack_into("<d", buf, v, velocity)
        struct.pack_into("<d", buf, e, effort)
        return bytes(buf)

    def decode(self, data: bytes | memoryview) -> tuple[int, float, float, float]:
        """Parse ``(stamp_ns, position, velocity, effort)``; NaN for an empty array.

        Raises:
            BagError: The bytes are not a JointState.
        """
        raw = bytes(data)
        if len(raw) == self.size and raw[:4] == b"\x00\x01\x00\x00":
            masked = bytearray(raw)
            masked[4:12] = b"\0" * 8
            for off in self.offsets:
                masked[off : off + 8] = b"\0" * 8
            if bytes(masked) == self._mask_bytes:
                sec, nsec = struct.unpack_from("<iI", raw, 4)
                p, v, e = (struct.unpack_from("<d", raw, off)[0] for off in self.offsets)
                return sec * 1_000_000_000 + nsec, p, v, e
        try:
            msg: Any = typestore().deserialize_cdr(raw, JOINT_STATE)
        except Exception as exc:  # rosbags raises several types for corrupt CDR
            msg_text = f"corrupt JointState message ({type(exc).__name__}: {exc})"
            raise BagError(msg_text) from None
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        vals = []
        for name in _FIELDS:
            arr = getattr(msg, name)
            vals.append(float(arr[0]) if len(arr) else math.nan)
        return stamp, vals[0], vals[1], vals[2]


def joint_state(
    stamp_ns: int,
    position: float,
    velocity: float,
    effort: float,
    *,
    joint: str = JOINT_NAME,
    frame_id: str = "",
) -> Any:
    """Build a typestore JointState (one joint) stamped ``stamp_ns`` [ns]."""
    store = typestore()
    types = store.types
    sec, nsec = split_ns(stamp_ns)
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
    )
    arr = functools.partial(np.array, dtype=np.float64)
    return types[JOINT_STATE](
        header=header, name=[joint], position=arr([position]), velocity=arr([velocity]), effort=arr([effort])
    )


def encode_clock(stamp_ns: int) -> bytes:
    """CDR bytes of a rosgraph_msgs/Clock at ``stamp_ns`` [ns]."""
    sec, nsec = split_ns(stamp_ns)
    return b"\x00\x01\x00\x00" + struct.pack("<iI", sec, nsec)


# --------------------------------------------------------------------------------------------
# writing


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
    """Create and open a rosbag2 version 9 writer at a new path.

    Args:
        path: Bag directory to create (must not exist).
        storage: ``mcap`` (default) or ``sqlite3``.

    Raises:
        BagError: Existing path, unknown storage or an OS error.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

    bag = Path(path)
    if storage not in STORAGES:
        msg = f"storage {storage!r} is not supported: expected one of {', '.join(STORAGES)}"
        raise BagError(msg)
    check_output_path(bag)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(bag, version=9, storage_plugin=plugin)
    try:
        writer.open()
    except (WriterError, OSError, sqlite3.Error) as exc:
        msg = f"{bag}: cannot create bag: {_os_text(exc)}"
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


def write_sidecar(path: Path, custom_data: Mapping[str, str]) -> None:
    """Write ``custom_data.json`` into the bag directory (for recordings that never close)."""
    (path / SIDECAR).write_text(json.dumps(dict(custom_data), indent=1, sort_keys=True) + "\n", encoding="utf-8")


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


def _os_text(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror + (f" ({exc.filename})" if exc.filename else "")
    return str(exc) or type(exc).__name__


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
        msg = f"{bag}: cannot write bag: {_os_text(exc)}"
        raise BagError(msg) from None
    except BaseException:
        with contextlib.suppress(Exception):
            writer.abort()
        raise
    return bag


# --------------------------------------------------------------------------------------------
# reading


@dataclass(frozen=True)
class DiagnosticSample:
    """One DiagnosticStatus of a ``diagnostics`` message.

    Attributes:
        stamp_ns: Header stamp of the DiagnosticArray [ns].
        name: Status name (the node).
        level: 0 OK, 1 WARN, 2 ERROR, 3 STALE.
        message: Status text.
        values: Key/value pairs as published.
    """

    stamp_ns: int
    name: str
    level: int
    message: str
    values: dict[str, str]


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag.

    Attributes:
        name: Absolute topic name.
        msgtype: ``pkg/msg/Name``.
        count: Number of messages read.
        offered_qos: Offered QoS profiles as recorded (dicts, rosbag2 v9 form).
    """

    name: str
    msgtype: str
    count: int
    offered_qos: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class RunData:
    """A bag read back: aligned signals and the context of the run.

    Attributes:
        path: The bag (directory, or the storage file for a bare file).
        storage: ``mcap`` or ``sqlite3``.
        stamp_ns: Stamps of the drive/state samples [ns], strictly increasing (int64).
        signals: Arrays aligned to ``stamp_ns``, names and units as in core.engine.SIGNALS
            (``t`` [s] from the stamp of sample 0); NaN where a topic had no message for a stamp.
        custom_data: The bag's custom_data (or the sidecar copy when the metadata is lost).
        topics: Every topic of the bag.
        counts: Messages per contract topic name (``drive/state``, ...).
        diagnostics: Every diagnostics status, in stamp order.
        clock_ns: Stamps of ``clock`` messages [ns].
        receive_ns: Per contract JointState topic, the bag's log time (when the recorder received
            the message) [ns], aligned to ``stamp_ns``; -1 where the topic had no message.
        namespace: Namespace of the contract topics ("" for none).
        truncated: True if the recording did not finish (metadata or file end missing).
        warnings: One-line notes (truncation, duplicate or unmatched stamps, ...).
    """

    path: Path
    storage: str
    stamp_ns: np.ndarray
    signals: dict[str, np.ndarray]
    custom_data: dict[str, str]
    topics: dict[str, TopicSummary]
    counts: dict[str, int]
    diagnostics: list[DiagnosticSample]
    clock_ns: np.ndarray
    receive_ns: dict[str, np.ndarray] = field(default_factory=dict)
    namespace: str = ""
    truncated: bool = False
    warnings: list[str] = field(default_factory=list)

    def config(self) -> Config | None:
        """The run's configuration from custom_data, or None if the bag has none.

        Raises:
            BagError: custom_data holds an invalid configuration.
        """
        text = self.custom_data.get("config")
        if text is None:
            return None
        from dc_servo_friction.core.params import Config
        from dc_servo_friction.core.schema import ConfigError

        try:
            values = json.loads(text)
            return Config.from_values(values)
        except (ValueError, ConfigError, TypeError) as exc:
            msg = f"{self.path}: custom_data 'config' is invalid: {exc}"
            raise BagError(msg) from None

    def custom_json(self, key: str) -> Any:
        """Parse a JSON custom_data value (None if absent or not JSON)."""
        text = self.custom_data.get(key)
        if text is None:
            return None
        try:
            return json.loads(text)
        except ValueError:
            return None

    @property
    def timing_mode(self) -> str:
        """``offline``, ``lockstep``, ``realtime`` or ``unknown``."""
        return self.custom_data.get("timing_mode", "unknown")

    @property
    def period_s(self) -> float:
        """Sample period [s]: from custom_data, else the median stamp difference (NaN if unknown)."""
        text = self.custom_data.get("period_ns")
        if text is not None:
            with contextlib.suppress(ValueError):
                return float(text) * 1.0e-9
        if self.stamp_ns.size > 1:
            return float(np.median(np.diff(self.stamp_ns))) * 1.0e-9
        return math.nan

    def select(self, keep: np.ndarray) -> RunData:
        """A copy restricted to the samples where the boolean mask ``keep`` is True."""
        keep = np.asarray(keep, dtype=bool)
        return RunData(
            path=self.path,
            storage=self.storage,
            stamp_ns=self.stamp_ns[keep],
            signals={k: v[keep] for k, v in self.signals.items()},
            custom_data=dict(self.custom_data),
            topics=dict(self.topics),
            counts=dict(self.counts),
            diagnostics=list(self.diagnostics),
            clock_ns=self.clock_ns.copy(),
            receive_ns={k: v[keep] for k, v in self.receive_ns.items()},
            namespace=self.namespace,
            truncated=self.truncated,
            warnings=list(self.warnings),
        )

    def has(self, topic: str) -> bool:
        """True if the contract topic (``drive/command``, ...) has at least one message."""
        return self.counts.get(topic, 0) > 0


@dataclass
class _Raw:
    """Messages as read, before alignment."""

    topics: dict[str, TopicSummary]
    messages: dict[str, list[tuple[int, bytes]]]  # absolute topic -> [(log time ns, data)]
    custom: dict[str, str]
    storage: str
    truncated: bool
    note: str = ""


def read_bag(
    path: str | Path,
    *,
    namespace: str | None = None,
    allow_truncated: bool = False,
    require: Sequence[str] = ("drive/state",),
    progress: Callable[[float], None] | None = None,
) -> RunData:
    """Read a bag written by the recorder or by :func:`write_result_bag`.

    Args:
        path: Bag directory (or its ``.mcap`` / ``.db3`` file).
        namespace: Namespace of the contract topics (default: the only one present).
        allow_truncated: Return what a recording that did not finish holds (``truncated=True``)
            instead of raising.
        require: Contract topics that must have messages.
        progress: Called with the fraction of messages decoded (0..1).

    Raises:
        BagError: Missing path, not a bag, a truncated bag (unless allowed), missing topics,
            corrupt messages. The message is one line.
    """
    bag = Path(path)
    raw = _read_raw(bag)
    if raw.truncated and not allow_truncated:
        total = sum(len(v) for v in raw.messages.values())
        msg = f"{bag}: truncated bag ({raw.note}); --allow-truncated reads the {total} messages before the cut"
        raise BagError(msg)
    return _assemble(bag, raw, namespace, require, progress)


@dataclass(frozen=True)
class RawMessages:
    """Every message of a bag, undecoded, in log-time order (what `dc-servo play` republishes).

    Attributes:
        topics: Topic name -> summary (type, count, offered QoS).
        messages: ``(log_time_ns, topic, cdr_bytes)`` sorted by log time (stable: the recorded order
            of messages with equal log times is kept).
        custom_data: The bag's custom_data.
        truncated: True if the recording did not finish.
    """

    topics: dict[str, TopicSummary]
    messages: list[tuple[int, str, bytes]]
    custom_data: dict[str, str]
    truncated: bool


def read_messages(path: str | Path, *, allow_truncated: bool = False) -> RawMessages:
    """Read every message of a bag without decoding it.

    Raises:
        BagError: Missing path, not a bag, a truncated bag (unless allowed).
    """
    bag = Path(path)
    raw = _read_raw(bag)
    if raw.truncated and not allow_truncated:
        msg = f"{bag}: truncated bag ({raw.note}); --allow-truncated reads the messages before the cut"
        raise BagError(msg)
    merged = [(log, topic, data) for topic, msgs in raw.messages.items() for log, data in msgs]
    order = sorted(range(len(merged)), key=lambda j: merged[j][0])
    return RawMessages(raw.topics, [merged[j] for j in order], dict(raw.custom), raw.truncated)


def _read_raw(bag: Path) -> _Raw:
    if not bag.exists():
        msg = f"{bag}: no such file or directory"
        raise BagError(msg)
    if bag.is_file():
        if bag.name == "metadata.yaml":
            return _read_raw(bag.parent)
        if bag.suffix == ".mcap":
            return _scan_mcap_file(bag, _load_sidecar(bag.parent))
        if bag.suffix == ".db3":
            return _read_sqlite_file(bag, _load_sidecar(bag.parent), truncated=False)
        msg = f"{bag}: not a bag (expected a bag directory, a .mcap or a .db3 file)"
        raise BagError(msg)
    if not bag.is_dir():
        msg = f"{bag}: not a bag (not a file or directory)"
        raise BagError(msg)
    files = sorted(bag.glob("*.mcap")) + sorted(bag.glob("*.db3"))
    if (bag / "metadata.yaml").is_file():
        try:
            return _read_with_rosbags(bag)
        except BagError as exc:
            if not files:
                raise
            recovered = _recover(bag, files, note=str(exc).split(": ", 1)[-1])
            return recovered
    if not files:
        msg = f"{bag}: not a bag (no metadata.yaml and no .mcap or .db3 file)"
        raise BagError(msg)
    return _recover(bag, files, note="metadata.yaml is missing: the recording did not finish")


def _recover(bag: Path, files: list[Path], note: str) -> _Raw:
    sidecar = _load_sidecar(bag)
    if len(files) > 1:
        msg = f"{bag}: {len(files)} storage files and no usable metadata; cannot tell their order"
        raise BagError(msg)
    file = files[0]
    raw = _scan_mcap_file(file, sidecar) if file.suffix == ".mcap" else _read_sqlite_file(file, sidecar, truncated=True)
    raw.truncated = True
    raw.note = note if not raw.note else f"{note}; {raw.note}"
    return raw


def _load_sidecar(directory: Path) -> dict[str, str]:
    file = directory / SIDECAR
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def _qos_dicts(qos: Sequence[Qos]) -> list[dict[str, Any]]:
    from rosbags.rosbag2.metadata import dump_qos_v9

    return [dict(d) for d in dump_qos_v9(list(qos))]


def _read_with_rosbags(bag: Path) -> _Raw:
    from rosbags.interfaces import ConnectionExtRosbag2
    from rosbags.rosbag2 import Reader, ReaderError

    messages: dict[str, list[tuple[int, bytes]]] = {}
    topics: dict[str, TopicSummary] = {}
    storage = "sqlite3" if any(bag.glob("*.db3")) else "mcap"
    try:
        with Reader(bag) as reader:
            custom = _metadata_custom_data(bag)
            types: dict[str, str] = {}
            qos: dict[str, list[dict[str, Any]]] = {}
            for conn in reader.connections:
                types[conn.topic] = conn.msgtype
                messages.setdefault(conn.topic, [])
                if isinstance(conn.ext, ConnectionExtRosbag2):
                    qos[conn.topic] = _qos_dicts(conn.ext.offered_qos_profiles)
            for conn, stamp, data in reader.messages():
                messages[conn.topic].append((stamp, bytes(data)))
    except ReaderError as exc:
        msg = f"{bag}: unreadable bag: {exc}"
        raise BagError(msg) from None
    except (OSError, sqlite3.Error, struct.error, EOFError, ValueError, KeyError) as exc:
        msg = f"{bag}: unreadable bag: {_os_text(exc)}"
        raise BagError(msg) from None
    for name, msgs in messages.items():
        topics[name] = TopicSummary(name, types[name], len(msgs), qos.get(name, []))
    if not custom:
        custom = _load_sidecar(bag)
    return _Raw(topics, messages, custom, storage, truncated=False)


def _metadata_custom_data(bag: Path) -> dict[str, str]:
    """The ``custom_data`` map of ``metadata.yaml`` (empty if absent)."""
    import yaml

    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text(encoding="utf-8"))
        custom = info["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _mcap_string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise struct.error("string exceeds its record")
    return bytes(buf[pos + 4 : end]).decode("utf-8"), end


def _scan_mcap_file(file: Path, sidecar: Mapping[str, str]) -> _Raw:
    """Read an MCAP file record by record, without its summary: works on files cut anywhere.

    Only uncompressed or zstd/lz4 chunks (as rosbags writes them) are supported. Stops at the first
    incomplete record; everything before it is returned.
    """
    try:
        data = file.read_bytes()
    except OSError as exc:
        msg = f"{file}: cannot read: {_os_text(exc)}"
        raise BagError(msg) from None
    magic = b"\x89MCAP0\r\n"
    if not data.startswith(magic):
        msg = f"{file}: not an MCAP file (bad magic)"
        raise BagError(msg)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, list[dict[str, Any]]]] = {}
    messages: dict[str, list[tuple[int, bytes]]] = {}
    note = ""
    complete = False

    def records(buf: memoryview, top: bool) -> Iterator[tuple[int, memoryview]]:
        nonlocal note
        pos = 8 if top else 0
        size = len(buf)
        while pos < size:
            if size - pos < 9:
                note = f"file ends inside a record header at byte {pos} of {size}" if top else "chunk is incomplete"
                return
            op = buf[pos]
            (length,) = struct.unpack_from("<Q", buf, pos + 1)
            end = pos + 9 + length
            if end > size:
                note = f"last record (op 0x{op:02x}) is cut at byte {size} of {end}"
                return
            yield op, buf[pos + 9 : end]
            pos = end

    def handle(op: int, rec: memoryview) -> None:
        if op == 0x03:  # schema
            (sid,) = struct.unpack_from("<H", rec, 0)
            name, _ = _mcap_string(rec, 2)
            schemas[sid] = name
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from("<HH", rec, 0)
            topic, pos = _mcap_string(rec, 4)
            _, pos = _mcap_string(rec, pos)  # message encoding
            qos = _channel_qos(rec, pos)
            channels[cid] = (topic, schemas.get(sid, ""), qos)
            messages.setdefault(topic, [])
        elif op == 0x05:  # message
            (cid,) = struct.unpack_from("<H", rec, 0)
            (log_time,) = struct.unpack_from("<Q", rec, 6)
            if cid in channels:
                messages[channels[cid][0]].append((log_time, bytes(rec[22:])))

    try:
        view = memoryview(data)
        for op, rec in records(view, top=True):
            if op == 0x06:  # chunk
                _, _, usize, _ = struct.unpack_from("<QQQI", rec, 0)
                compression, pos = _mcap_string(rec, 28)
                (csize,) = struct.unpack_from("<Q", rec, pos)
                payload = bytes(rec[pos + 8 : pos + 8 + csize])
                if compression:
                    from rosbags.rosbag2.storage_mcap import decompress

                    payload = decompress(payload, compression, usize, 0)
                for inner_op, inner in records(memoryview(payload), top=False):
                    handle(inner_op, inner)
            elif op == 0x02:  # footer
                complete = True
                break
            else:
                handle(op, rec)
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        note = f"corrupt record ({exc})"
    topics = {
        topic: TopicSummary(topic, msgtype, len(messages[topic]), qos) for topic, msgtype, qos in channels.values()
    }
    raw = _Raw(topics, messages, dict(sidecar), "mcap", truncated=not complete, note=note if not complete else "")
    if not complete and not note:
        raw.note = "MCAP footer missing"
    return raw


def _channel_qos(rec: memoryview, pos: int) -> list[dict[str, Any]]:
    """Parse the ``offered_qos_profiles`` entry of an MCAP channel's metadata map."""
    try:
        (n,) = struct.unpack_from("<I", rec, pos)
        pos += 4
        end = pos + n
        while pos < end:
            key, pos = _mcap_string(rec, pos)
            value, pos = _mcap_string(rec, pos)
            if key == "offered_qos_profiles" and value:
                from rosbags.rosbag2.metadata import parse_qos

                return _qos_dicts(parse_qos(value))
    except Exception:  # QoS is informational; a bad entry must not make the data unreadable
        return []
    return []


def _read_sqlite_file(file: Path, sidecar: Mapping[str, str], truncated: bool) -> _Raw:
    """Read a rosbag2 .db3 with plain sqlite3 (read-only; works without metadata.yaml)."""
    try:
        conn = sqlite3.connect(f"file:{file}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        msg = f"{file}: cannot open sqlite3 storage: {exc}"
        raise BagError(msg) from None
    try:
        rows = conn.execute("SELECT id, name, type, offered_qos_profiles FROM topics").fetchall()
        names = {int(r[0]): (str(r[1]), str(r[2]), str(r[3] or "")) for r in rows}
        messages: dict[str, list[tuple[int, bytes]]] = {name: [] for name, _, _ in names.values()}
        for tid, stamp, blob in conn.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id"):
            if tid in names:
                messages[names[tid][0]].append((int(stamp), bytes(blob)))
    except sqlite3.Error as exc:
        msg = f"{file}: not a rosbag2 sqlite3 storage: {exc}"
        raise BagError(msg) from None
    finally:
        conn.close()
    topics: dict[str, TopicSummary] = {}
    from rosbags.rosbag2.metadata import parse_qos

    for name, msgtype, qos_text in names.values():
        try:
            qos = _qos_dicts(parse_qos(qos_text)) if qos_text else []
        except Exception:  # informational only
            qos = []
        topics[name] = TopicSummary(name, msgtype, len(messages[name]), qos)
    return _Raw(topics, messages, dict(sidecar), "sqlite3", truncated=truncated)


def _namespaces(topics: Mapping[str, TopicSummary]) -> list[str]:
    suffix = "/drive/state"
    return sorted({name[: -len(suffix)] for name in topics if name.endswith(suffix)})


def _assemble(
    bag: Path,
    raw: _Raw,
    namespace: str | None,
    require: Sequence[str],
    progress: Callable[[float], None] | None,
) -> RunData:
    found = _namespaces(raw.topics)
    if namespace is None:
        if len(found) > 1:
            msg = f"{bag}: contract topics under several namespaces ({', '.join(n or '/' for n in found)}); choose one"
            raise BagError(msg)
        ns = found[0] if found else ""
    else:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    by_contract: dict[str, str] = {}
    for name in TOPIC_BY_NAME:
        full = f"{ns}/{name}"
        if full in raw.topics:
            by_contract[name] = full
        elif name == "clock" and "/clock" in raw.topics:
            by_contract[name] = "/clock"
    counts = {name: len(raw.messages.get(full, [])) for name, full in by_contract.items()}
    missing = [name for name in require if counts.get(name, 0) == 0]
    if missing:
        have = ", ".join(sorted(raw.topics)) or "no topics"
        what = "truncated bag without" if raw.truncated else "bag without"
        msg = f"{bag}: {what} messages on {', '.join(f'{ns}/{m}' for m in missing)} (it has: {have})"
        raise BagError(msg)
    warnings: list[str] = []
    if raw.truncated:
        warnings.append(f"truncated bag: {raw.note}")
    codec = JointStateCodec()
    total = sum(counts.get(t, 0) for t in JOINT_TOPICS) or 1
    done = 0
    decoded: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for topic in JOINT_TOPICS:
        full = by_contract.get(topic, "")
        msgs = raw.messages.get(full, [])
        stamps = np.empty(len(msgs), dtype=np.int64)
        values = np.empty((len(msgs), 3), dtype=float)
        logs = np.fromiter((log for log, _ in msgs), dtype=np.int64, count=len(msgs))
        for j, (_, data) in enumerate(msgs):
            try:
                s, p, v, e = codec.decode(data)
            except BagError as exc:
                msg = f"{bag}: {full} message {j}: {exc}"
                raise BagError(msg) from None
            stamps[j] = s
            values[j] = (p, v, e)
            done += 1
            if progress is not None and done % 20000 == 0:
                progress(done / total)
        decoded[topic] = (stamps, values, logs)
    if progress is not None:
        progress(1.0)
    base_raw = decoded["drive/state"][0] if "drive/state" in decoded else np.empty(0, dtype=np.int64)
    base = np.unique(base_raw)
    if base.size != base_raw.size:
        warnings.append(
            f"drive/state: {base_raw.size - base.size} duplicate stamps (the last message of a stamp is used)"
        )
    origin = _origin(raw.custom, base)
    signals: dict[str, np.ndarray] = {"t": (base - origin).astype(np.float64) / 1.0e9}
    receive: dict[str, np.ndarray] = {}
    for topic, (stamps, values, logs) in decoded.items():
        if topic not in by_contract:
            continue
        idx = np.searchsorted(base, stamps)
        ok = idx < base.size
        ok[ok] = base[idx[ok]] == stamps[ok]
        # The model runs a few samples ahead of the drive: stamps after the last drive sample are expected.
        stray = int(((~ok) & (stamps <= (base[-1] if base.size else -1))).sum())
        if topic != "drive/state" and stray:
            warnings.append(f"{topic}: {stray} messages with stamps that match no drive/state sample")
        rec = np.full(base.size, -1, dtype=np.int64)
        rec[idx[ok]] = logs[ok]
        receive[topic] = rec
        for name, (src, fld) in SIGNAL_SOURCES.items():
            if src != topic:
                continue
            out = np.full(base.size, math.nan)
            out[idx[ok]] = values[ok, _FIELDS.index(fld)]
            signals[name] = out
    diagnostics = _decode_diagnostics(bag, raw.messages.get(by_contract.get("diagnostics", ""), []))
    clock_msgs = raw.messages.get(by_contract.get("clock", ""), [])
    clock = np.array([_clock_ns(d) for _, d in clock_msgs], dtype=np.int64)
    return RunData(
        path=bag,
        storage=raw.storage,
        stamp_ns=base,
        signals=signals,
        custom_data=dict(raw.custom),
        topics=raw.topics,
        counts={name: counts.get(name, 0) for name in TOPIC_BY_NAME},
        diagnostics=diagnostics,
        clock_ns=clock,
        receive_ns=receive,
        namespace=ns,
        truncated=raw.truncated,
        warnings=warnings,
    )


def _origin(custom: Mapping[str, str], base: np.ndarray) -> int:
    text = custom.get("stamp_origin_ns")
    if text is not None:
        with contextlib.suppress(ValueError):
            return int(text)
    return int(base[0]) if base.size else 0


def _clock_ns(data: bytes) -> int:
    if len(data) >= 12:
        sec, nsec = struct.unpack_from("<iI", data, 4)
        return int(sec) * 1_000_000_000 + int(nsec)
    return -1


def _decode_diagnostics(bag: Path, msgs: Sequence[tuple[int, bytes]]) -> list[DiagnosticSample]:
    out: list[DiagnosticSample] = []
    if not msgs:
        return out
    store = typestore()
    for j, (_, data) in enumerate(msgs):
        try:
            msg: Any = store.deserialize_cdr(data, DIAGNOSTIC_ARRAY)
        except Exception as exc:  # rosbags raises several types for corrupt CDR
            text = f"{bag}: diagnostics message {j}: corrupt DiagnosticArray ({type(exc).__name__})"
            raise BagError(text) from None
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        for status in msg.status:
            level = status.level
            out.append(
                DiagnosticSample(
                    stamp_ns=stamp,
                    name=str(status.name),
                    level=int(level[0] if isinstance(level, (bytes, bytearray)) else level),
                    message=str(status.message),
                    values={str(kv.key): str(kv.value) for kv in status.values},
                )
            )
    out.sort(key=lambda d: d.stamp_ns)
    return out

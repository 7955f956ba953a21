"""The recorder's core: a bounded queue and one writer thread that owns the bag writer (no rclpy).

The ROS recorder node (:mod:`dc_servo_friction.nodes.recorder`) only converts its subscriptions'
raw CDR callbacks into :meth:`BagRecorder.offer` calls; everything that touches the bag happens
here, in one thread, so the callbacks never block on disk I/O.

Durability: every ``flush_period_s`` the writer thread closes the pending MCAP chunk and flushes
the file to the operating system (sqlite3: commits). A SIGKILLed recorder therefore loses at most
the messages received during the last ``flush_period_s`` plus those still waiting in the queue;
the bag then has no ``metadata.yaml`` and no MCAP summary, and
:func:`~dc_servo_friction.bag.align.read_bag` with ``allow_truncated=True`` (``dc-servo analyze
--allow-truncated``) reads everything before the cut (the ``mcap`` package's non-seeking reader reads
it as well, until it reaches the cut).

Hand-off: the callbacks append to a deque (atomic under the GIL, no lock, no wake-up) and the
writer thread drains it every :data:`WRITER_POLL_S`. A queue.Queue woke the writer once per
message (thousands of thread switches and GIL hand-offs a second at 1 kHz on seven topics); a
drain every 10 ms costs 100 wake-ups a second and adds at most 10 ms to the SIGKILL loss bound.

Errors: a write error (disk full, I/O error) stops the writer thread; :attr:`BagRecorder.error`
holds a one-line message; :meth:`BagRecorder.close` then still tries to finish the bag, and what
was flushed before the error stays readable as a truncated bag.
"""

from __future__ import annotations

import contextlib
import sqlite3
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from dc_servo_friction.bag.codec import leading_stamp_ns
from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.metadata import write_sidecar
from dc_servo_friction.bag.writer import add_contract_connection, check_output_path, flush_writer, open_writer
from dc_servo_friction.core.schema import SPECS

if TYPE_CHECKING:
    from rosbags.interfaces import Connection, Qos
    from rosbags.rosbag2 import Writer

#: Default bound of the queue between the callbacks and the writer thread [messages] (the schema's).
DEFAULT_QUEUE_SIZE = int(SPECS["recorder.queue_size"].default)  # type: ignore[arg-type]
#: Default period of the writer's flush (the SIGKILL loss bound) [s] (the schema's).
DEFAULT_FLUSH_PERIOD_S = float(SPECS["recorder.flush_period"].default)  # type: ignore[arg-type]
#: Period of the writer thread's drain of the hand-off queue [s] (at most the flush period).
WRITER_POLL_S = 0.01


@dataclass
class _Message:
    topic: str
    msgtype: str
    log_ns: int
    data: bytes
    qos: Sequence[Qos] = ()


@dataclass
class _Custom:
    key: str
    value: str


@dataclass
class RecorderStats:
    """Counters of a recording.

    Attributes:
        received: Messages offered, per topic.
        written: Messages written, per topic.
        dropped: Messages dropped because the queue was full (or the writer had stopped).
        max_queue: Largest queue length seen by the writer thread.
        flushes: Number of flushes.
        max_flush_s: Longest flush [s].
        lost: Samples missing per topic: gaps in the sample stamps (k dt) of the stamped contract
            topics. A gap is a period the publisher skipped (a real-time drive descheduled for more
            than nodes.drive.LATE_PUBLISH_MAX periods: ``unpublished_periods``) or a message lost in
            transport (a reliable keep-last history overwrites what a slow reader has not taken).
            Either way the bag does not have it, and it is counted rather than silently absent.
    """

    received: dict[str, int] = field(default_factory=dict)
    written: dict[str, int] = field(default_factory=dict)
    dropped: int = 0
    max_queue: int = 0
    flushes: int = 0
    max_flush_s: float = 0.0
    lost: dict[str, int] = field(default_factory=dict)


#: Types whose CDR starts with a std_msgs/Header (stamp first), so gaps in k = stamp / dt can be counted.
STAMPED_TYPES = frozenset({"sensor_msgs/msg/JointState"})


class GapCounter:
    """Counts samples missing from stamped streams whose stamps are k * period_ns (the contract topics).

    Args:
        period_ns: Sample period [ns] (> 0).
    """

    def __init__(self, period_ns: int) -> None:
        """Start with no stream seen."""
        if period_ns <= 0:
            msg = f"period_ns = {period_ns!r} is out of range: expected > 0 ns"
            raise ValueError(msg)
        self.period_ns = period_ns
        self.last_k: dict[str, int] = {}
        self.lost: dict[str, int] = {}

    def observe(self, topic: str, cdr: bytes) -> None:
        """Account for one message; a jump of the sample index by more than one counts the gap as missing.

        A stamp at or before the last one (a restarted drive, a replayed sample) restarts the stream.
        """
        k = (leading_stamp_ns(cdr, 0) + self.period_ns // 2) // self.period_ns
        last = self.last_k.get(topic)
        if last is not None and k > last + 1:
            self.lost[topic] = self.lost.get(topic, 0) + (k - last - 1)
        self.last_k[topic] = k


class BagRecorder:
    """Queue + writer thread writing raw CDR messages to a new bag.

    Args:
        path: New bag directory (refused if it exists).
        storage: ``mcap`` or ``sqlite3``.
        custom_data: custom_data of the bag (also written to the sidecar file at once).
        flush_period_s: Flush period [s] (> 0).
        queue_size: Queue bound [messages] (> 0).
        sample_period_ns: Control period [ns]; when given, gaps in the sample stamps of the stamped
            topics are counted in ``stats.lost`` (see :class:`GapCounter`).

    Raises:
        BagError: The output path exists, or the bag cannot be created.
    """

    def __init__(
        self,
        path: str | Path,
        storage: str = "mcap",
        custom_data: Mapping[str, str] | None = None,
        flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
        queue_size: int = DEFAULT_QUEUE_SIZE,
        *,
        sample_period_ns: int | None = None,
    ) -> None:
        """Create the bag and its sidecar; the writer thread starts with :meth:`start`."""
        if not flush_period_s > 0.0:
            msg = f"flush_period = {flush_period_s!r} is out of range: expected > 0 s"
            raise BagError(msg)
        if queue_size < 1:
            msg = f"queue_size = {queue_size!r} is out of range: expected >= 1 messages"
            raise BagError(msg)
        self.path = Path(path)
        self.flush_period_s = flush_period_s
        self._custom = dict(custom_data or {})
        self._storage = storage
        check_output_path(self.path)
        self._queue_size = queue_size
        # Messages, custom data and the end marker (None); only messages count against queue_size.
        self._items: deque[_Message | _Custom | None] = deque()
        self._wake = threading.Event()  # close() and custom data: do not wait for the next poll
        self._poll_s = min(WRITER_POLL_S, flush_period_s)
        self._connections: dict[tuple[str, str], Connection] = {}
        self._writer: Writer | None = None
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._closed = False
        self._opened = threading.Event()
        self._open_error: str | None = None
        self.stats = RecorderStats()
        self._gaps = GapCounter(sample_period_ns) if sample_period_ns else None
        if self._gaps is not None:
            self.stats.lost = self._gaps.lost
        self.error: str | None = None
        self.failed = threading.Event()

    # ---- producer side (callbacks) -----------------------------------------------------------
    def start(self, timeout_s: float = 30.0) -> None:
        """Start the writer thread; it creates the bag (sqlite3 objects must stay in one thread).

        Raises:
            BagError: The bag cannot be created (the output path appeared meanwhile, OS error).
        """
        self._thread.start()
        if not self._opened.wait(timeout_s):
            msg = f"{self.path}: the writer thread did not create the bag within {timeout_s:g} s"
            raise BagError(msg)
        if self._open_error is not None:
            self._closed = True
            raise BagError(self._open_error)

    def _open(self) -> Writer:
        writer = open_writer(self.path, self._storage)
        try:
            write_sidecar(self.path, self._custom)
            for key, value in self._custom.items():
                writer.set_custom_data(key, value)
        except OSError as exc:
            with contextlib.suppress(Exception):
                writer.abort()
            msg = f"{self.path}: cannot write: {exc.strerror or exc}"
            raise BagError(msg) from None
        return writer

    def offer(self, topic: str, msgtype: str, log_ns: int, data: bytes, qos: Sequence[Qos] = ()) -> bool:
        """Enqueue one message; never blocks. False if it was dropped (queue full or writer stopped).

        Args:
            topic: Absolute topic name.
            msgtype: ``pkg/msg/Name``.
            log_ns: Receive time [ns] (the bag's log time).
            data: Serialised CDR, as received.
            qos: Offered QoS of the topic's publishers (used when the topic's connection is created).
        """
        rec = self.stats.received
        rec[topic] = rec.get(topic, 0) + 1
        if self._gaps is not None and msgtype in STAMPED_TYPES and len(data) >= 12:
            self._gaps.observe(topic, data)
        if self.failed.is_set() or self._closed or len(self._items) >= self._queue_size:
            self.stats.dropped += 1
            return False
        self._items.append(_Message(topic, msgtype, log_ns, data, qos))
        return True

    def set_custom_data(self, key: str, value: str) -> None:
        """Set a custom_data entry (applied by the writer thread, also to the sidecar)."""
        self._items.append(_Custom(key, value))
        self._wake.set()

    @property
    def queue_length(self) -> int:
        """Messages waiting for the writer thread."""
        return len(self._items)

    # ---- writer thread -------------------------------------------------------------------------
    def _fail(self, what: str, exc: BaseException) -> None:
        text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc) or type(exc).__name__
        self.error = f"{self.path}: {what}: {text}"
        self.failed.set()

    def _flush(self) -> None:
        assert self._writer is not None
        t0 = time.perf_counter()
        flush_writer(self._writer)
        dt = time.perf_counter() - t0
        self.stats.flushes += 1
        self.stats.max_flush_s = max(self.stats.max_flush_s, dt)

    def _run(self) -> None:
        try:
            writer = self._writer = self._open()
        except BagError as exc:
            self._open_error = str(exc)
            self._opened.set()
            return
        self._opened.set()
        try:
            self._write_loop(writer)
        finally:
            self._finish(writer)

    def _write_loop(self, writer: Writer) -> None:
        written = self.stats.written
        items = self._items
        next_flush = time.monotonic() + self.flush_period_s
        dirty = False
        done = False
        try:
            while not done:
                if not items:  # a backlog left by a flush below is drained at once
                    self._wake.wait(self._poll_s)
                self._wake.clear()  # an append after this is drained below or at the next poll
                self.stats.max_queue = max(self.stats.max_queue, len(items))
                # Drain until the queue is empty or a flush is due (a backlog must not delay the
                # flush: it is the SIGKILL loss bound).
                while items and not (dirty and time.monotonic() >= next_flush):
                    item = items.popleft()
                    if item is None:
                        done = True
                        break
                    if isinstance(item, _Message):
                        key = (item.topic, item.msgtype)
                        conn = self._connections.get(key)
                        if conn is None:
                            conn = add_contract_connection(writer, item.topic, item.msgtype, item.qos)
                            self._connections[key] = conn
                        writer.write(conn, item.log_ns, item.data)
                        written[item.topic] = written.get(item.topic, 0) + 1
                        dirty = True
                    else:
                        self._custom[item.key] = item.value
                        writer.set_custom_data(item.key, item.value)
                        write_sidecar(self.path, self._custom)
                if time.monotonic() >= next_flush:
                    if dirty:
                        self._flush()
                        dirty = False
                    next_flush = time.monotonic() + self.flush_period_s
            if dirty:
                self._flush()
        except (OSError, sqlite3.Error, BagError) as exc:
            self._fail("write error, recording stopped", exc)
        except Exception as exc:  # a bug must not hang the recorder; report it as a write error
            self._fail(f"writer thread failed ({type(exc).__name__})", exc)

    # ---- shutdown ------------------------------------------------------------------------------
    def close(self, timeout_s: float = 30.0) -> None:
        """Drain the queue, stop the writer thread and finish the bag (metadata.yaml written).

        After a write error the bag is closed as far as possible; what was flushed before stays
        readable (as a truncated bag if the summary cannot be written).

        Raises:
            BagError: The writer thread did not finish within ``timeout_s`` or the bag could not be
                finished; :attr:`error` holds the same message.
        """
        if self._closed:
            return
        self._closed = True
        if self._thread.is_alive():
            self._items.append(None)  # after every message offered so far
            self._wake.set()
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self._fail("close", TimeoutError(f"writer thread still busy after {timeout_s:g} s"))
                raise BagError(self.error)
        self._drain()  # left over by a writer that stopped on an error
        if self.error is not None:
            raise BagError(self.error)

    def _finish(self, writer: Writer) -> None:
        """Writer thread, at its end: finish the bag (metadata) even after a write error."""
        for key, value in self._final_custom().items():
            with contextlib.suppress(Exception):
                writer.set_custom_data(key, value)
        try:
            writer.close()
        except Exception as exc:  # OSError, sqlite3.Error, WriterError: the bag stays as flushed
            if self.error is None:
                self._fail("cannot finish the bag", exc)
            with contextlib.suppress(Exception):
                writer.abort()

    def _drain(self) -> None:
        while self._items:
            if isinstance(self._items.popleft(), _Message):
                self.stats.dropped += 1

    def _final_custom(self) -> dict[str, str]:
        s = self.stats
        return {
            "recorder_received": str(sum(s.received.copy().values())),  # copy(): atomic under the GIL
            "recorder_written": str(sum(s.written.values())),
            "recorder_dropped": str(s.dropped),
            "recorder_missing_samples": str(sum(s.lost.copy().values())),
        }

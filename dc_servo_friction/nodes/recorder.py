"""The `recorder` node: every topic of the contract to a rosbag2 bag (rosbags, MCAP or sqlite3).

``ros2 run dc_servo_friction recorder --ros-args --params-file run.yaml -p recorder.output:=out/bag``

Subscribes to every topic of :data:`dc_servo_friction.contract.TOPICS` (``clock`` and ``diagnostics``
absolute: :func:`~dc_servo_friction.contract.topic_path`) with ``raw=True``; each callback hands the CDR
bytes, unchanged, to
:class:`~dc_servo_friction.bag.recording.BagRecorder`, whose one writer thread owns the
rosbags writer. Connections are created on a topic's first message, with the type definition of
the Jazzy typestore and the publishers' offered QoS profiles. The log time of each message is its
receive time on the node's ROS clock: the system clock in real time, where the header stamps are
ROS time too, and the simulation time of ``/clock`` with ``use_sim_time`` (lock-step), where the
stamps are simulation time; so a bag's log times and stamps share one time base. The MCAP publish
time is the sender's stamp (:mod:`dc_servo_friction.bag.jazzy`). ``drive/epoch`` is latched: its
reader is transient local, so the bag has it whenever the recorder starts.

Parameters: the ``recorder.*`` keys of the schema (:mod:`dc_servo_friction.core.schema`; all
read-only), declared like every node's (:func:`~dc_servo_friction.core.schema.keys_for_node`):

* ``recorder.output`` (required): bag directory to create. An existing path is refused: exit 2.
* ``recorder.storage``: ``mcap`` (default) or ``sqlite3``.
* ``recorder.flush_period`` [s]: the writer closes the MCAP chunk and flushes the file (sqlite3:
  commits) this often. A SIGKILL loses the messages of about the last flush period plus those still
  queued; the bag then reads with ``dc-servo analyze --allow-truncated`` up to the cut.
* ``recorder.queue_size`` [messages]: bound of the queue between the callbacks and the writer
  thread; messages that find it full are dropped and counted (diagnostics key ``dropped_messages``,
  custom_data ``recorder_dropped``, shutdown report).
* ``recorder.discovery_period`` [s]: how often the graph is polled for new nodes (their parameters
  go into custom_data ``node_parameters``).
* every experiment parameter (drive.*, friction.*, ...), normally from the run's shared params file
  (section ``/**``): they give the bag's custom_data ``config``, ``compensation_mode``,
  ``reference`` and ``gain``; ``timing.mode`` gives ``timing_mode``.

Diagnostics (status ``/recorder``): ``received <topic>`` per topic, ``received_messages``,
``written_messages``, ``dropped_messages``, ``queue_length``, ``max_queue_length``, ``flushes``,
``max_flush_ms``, plus the keys every node publishes.

custom_data also holds the package version, git revision, start time and, best effort, the
parameters of every other node of the graph (fetched through their parameter services when they
appear). SIGINT or SIGTERM closes the bag properly (metadata written) and exits 0. A write error
(disk full) stops the recorder with a one-line message and exit 1; what was flushed stays readable.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.qos import QoSProfile

from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.metadata import custom_data_for, utc_now_iso
from dc_servo_friction.bag.recording import BagRecorder
from dc_servo_friction.contract import EPOCH_TOPIC, JOINT_STATE, TOPICS, message_class, topic_path
from dc_servo_friction.core.schema import ConfigError, Value, group_values
from dc_servo_friction.nodes.base import ServoNode
from dc_servo_friction.nodes.host import BATCH, Steps
from dc_servo_friction.nodes.messages import data_qos, epoch_qos
from dc_servo_friction.nodes.parameters import plain
from dc_servo_friction.nodes.process import StopFlag, run_node

#: Bytes of a serialized stamped message holding its header stamp (after the CDR encapsulation header).
_STAMP_BYTES = slice(4, 12)

_INFINITE_NS = 2**63 - 1


def _qos_time(duration: Any) -> Any:
    from rosbags.interfaces import QosTime

    ns = int(getattr(duration, "nanoseconds", 0))
    if ns >= _INFINITE_NS or ns < 0:
        return QosTime(2147483647, 4294967295)  # rosbag2's "infinite"
    sec, nsec = divmod(ns, 1_000_000_000)
    return QosTime(sec, nsec)


def to_rosbags_qos(profile: QoSProfile) -> Any:
    """An rclpy QoSProfile as a rosbags ``Qos`` (the enums share rmw's values)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

    return Qos(
        QosHistory(int(profile.history)),
        int(profile.depth),
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        _qos_time(profile.deadline),
        _qos_time(profile.lifespan),
        QosLiveliness(int(profile.liveliness)),
        _qos_time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


@dataclass(frozen=True)
class RecorderParams:
    """The ``recorder.*`` parameters (meaning, units and ranges in the schema).

    Attributes:
        output: Bag directory to create.
        storage: Bag storage plugin.
        flush_period: Writer flush period [s].
        queue_size: Bound of the callback-to-writer queue [messages].
        discovery_period: Graph poll period [s].
    """

    output: str
    storage: str
    flush_period: float
    queue_size: int
    discovery_period: float

    @staticmethod
    def from_values(values: Mapping[str, Value]) -> RecorderParams:
        """Take the ``recorder.*`` entries of ``values`` (missing keys take the schema defaults)."""
        return RecorderParams(**group_values(values, "recorder"))  # type: ignore[arg-type]


class RecorderNode(ServoNode):
    """Raw subscriptions to every contract topic, handed to a BagRecorder."""

    WATCHDOG_FROM_STOP = False  # closing a long bag may take a while; the watchdog starts after it

    def __init__(self) -> None:
        """Declare the parameters, create the bag and subscribe.

        Raises:
            ConfigError: Bad parameter, or the output path exists (exit 2).
        """
        super().__init__("recorder")
        params = RecorderParams.from_values(self.values)
        output, storage = params.output, params.storage
        self.discovery_period = params.discovery_period
        self.node_parameters: dict[str, dict[str, Any]] = {
            self.get_fully_qualified_name(): {k: plain(v) for k, v in self.values.items()}
        }
        custom = custom_data_for(
            self.config,
            writer="recorder",
            timing_mode=self.timing.mode,
            start_time=utc_now_iso(),
            node_parameters=self.node_parameters,
        )
        try:
            self.rec = BagRecorder(
                output,
                storage,
                custom,
                flush_period_s=params.flush_period,
                queue_size=params.queue_size,
                sample_period_ns=round(self.config.control.dt_s * 1e9),
            )
        except BagError as exc:
            raise ConfigError(str(exc)) from None
        self.rec.start()
        self.output = output
        self._qos_known: dict[str, list[Any]] = {}
        self._subs: list[Any] = []
        for topic in TOPICS:
            name = topic_path(topic.name)
            # Diagnostics and clock too: their publishers keep less, and a deep reader costs nothing.
            qos = epoch_qos() if topic.name == EPOCH_TOPIC else data_qos()
            resolved = self.resolve_topic_name(name)
            callback = self._callback(resolved, topic.type)
            sub = self.create_subscription(message_class(topic.type), resolved, callback, qos, raw=True)
            self._subs.append(sub)
        self._pending_params: set[str] = set()
        self._next_discovery = 0.0
        self.get_logger().info(f"recording {len(self._subs)} topics to {output} ({storage})")

    def _callback(self, topic: str, msgtype: str) -> Any:
        """A raw callback for one subscription: enqueue, nothing else (QoS looked up once per topic)."""
        offer = self.rec.offer
        known = self._qos_known
        stamped = msgtype == JOINT_STATE
        last_stamp = [b""]
        clock = self.get_clock()
        sim_time = bool(self.get_parameter("use_sim_time").value)

        def on_message(data: bytes) -> None:
            if stamped:
                # A sample offered again (lock-step re-offer, or a command answered again) has the
                # same header stamp (CDR: 4-byte encapsulation, then sec and nanosec): record it once.
                stamp = data[_STAMP_BYTES]
                if stamp == last_stamp[0]:
                    self.count("duplicates")
                    return
                last_stamp[0] = stamp
            now = clock.now().nanoseconds if sim_time else time.time_ns()  # time_ns: the ROS clock, cheaper
            qos = known.get(topic)
            if qos is None:
                qos = self._offered_qos(topic)
            offer(topic, msgtype, now, data, qos)
            self.samples += 1

        return on_message

    def _offered_qos(self, topic: str) -> list[Any]:
        infos = self.get_publishers_info_by_topic(topic)
        qos = [to_rosbags_qos(i.qos_profile) for i in infos]
        self._qos_known[topic] = qos
        return qos

    # ---- other nodes' parameters (best effort) --------------------------------------------------
    def _discover(self) -> None:
        me = self.get_fully_qualified_name()
        for name, ns in self.get_node_names_and_namespaces():
            fqn = (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name
            if fqn == me or fqn in self.node_parameters or fqn in self._pending_params:
                continue
            client = self.create_client(ListParameters, f"{fqn}/list_parameters")
            if not client.service_is_ready():
                self.destroy_client(client)
                continue
            self._pending_params.add(fqn)
            future = client.call_async(ListParameters.Request())
            future.add_done_callback(lambda f, n=fqn, c=client: self._on_list(n, c, f))

    def _on_list(self, fqn: str, client: Any, future: Any) -> None:
        self.destroy_client(client)
        result = future.result()
        if result is None:
            self._pending_params.discard(fqn)
            return
        names = list(result.result.names)
        getter = self.create_client(GetParameters, f"{fqn}/get_parameters")
        req = GetParameters.Request(names=names)
        fut = getter.call_async(req)
        fut.add_done_callback(lambda f: self._on_get(fqn, getter, names, f))

    def _on_get(self, fqn: str, client: Any, names: list[str], future: Any) -> None:
        from rclpy.parameter import parameter_value_to_python

        self.destroy_client(client)
        self._pending_params.discard(fqn)
        result = future.result()
        if result is None:
            return
        self.node_parameters[fqn] = {
            n: plain(parameter_value_to_python(v)) for n, v in zip(names, result.values, strict=False)
        }
        self.rec.set_custom_data("node_parameters", json.dumps(self.node_parameters, sort_keys=True, default=str))

    # ---- diagnostics and loop ---------------------------------------------------------------------
    def status(self) -> tuple[int, str]:
        """WARN while messages are being dropped, ERROR after a write error."""
        if self.rec.error:
            return 2, self.rec.error
        if self.rec.stats.dropped:
            return 1, f"{self.rec.stats.dropped} messages dropped (queue full)"
        lost = sum(self.rec.stats.lost.copy().values())
        if lost:
            return 1, f"{lost} samples missing (gaps in the sample stamps: skipped periods or transport loss)"
        return 0, "recording"

    def extra_values(self) -> dict[str, str]:
        """Recorder counters for diagnostics and the shutdown report."""
        s = self.rec.stats
        per_topic = {f"received {topic}": str(n) for topic, n in sorted(s.received.copy().items())}
        per_topic.update({f"missing {topic}": str(n) for topic, n in sorted(s.lost.copy().items())})
        return {
            **per_topic,
            "received_messages": str(sum(s.received.values())),
            "written_messages": str(sum(s.written.values())),
            "dropped_messages": str(s.dropped),
            "missing_samples": str(sum(s.lost.copy().values())),
            "queue_length": str(self.rec.queue_length),
            "max_queue_length": str(s.max_queue),
            "flushes": str(s.flushes),
            "max_flush_ms": f"{s.max_flush_s * 1e3:.2f}",
        }

    def steps(self, stop: StopFlag) -> Steps:
        """Spin until SIGINT/SIGTERM or a write error; then close the bag. Exit 0, or 1 on an error."""
        code = 0
        try:
            while not stop:
                yield BATCH, 0.05  # every message of 50 ms in one call
                if self.rec.failed.is_set():
                    code = 1
                    break
                now = time.monotonic()
                if now >= self._next_discovery:
                    self._next_discovery = now + self.discovery_period
                    self._discover()
                self.maybe_publish_diagnostics()
        finally:
            try:
                self.rec.close()
            except BagError as exc:
                print(f"recorder: error: {exc}", file=sys.stderr, flush=True)
                code = 1
        s = self.rec.stats
        print(
            f"recorder: {sum(s.written.values())} messages written to {self.output}, "
            f"{s.dropped} dropped" + (" (bag closed)" if code == 0 else " (bag incomplete)"),
            flush=True,
        )
        return code


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction recorder`."""
    return run_node("recorder", RecorderNode, argv)


if __name__ == "__main__":
    sys.exit(main())

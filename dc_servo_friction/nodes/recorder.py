"""The `recorder` node: every topic of the contract to a rosbag2 bag (rosbags, MCAP or sqlite3).

``ros2 run dc_servo_friction recorder --ros-args --params-file run.yaml -p output:=out/bag``

Subscribes to every topic of :data:`dc_servo_friction.contract.TOPICS` (``clock`` as ``/clock``)
with ``raw=True``; each callback hands the CDR bytes, unchanged, to
:class:`~dc_servo_friction.bag.recording.BagRecorder`, whose one writer thread owns the
rosbags writer. Connections are created on a topic's first message, with the type definition of
the Jazzy typestore and the publishers' offered QoS profiles. The log time of each message is the
wall-clock receive time (also in lock-step runs, so loop timing can be analysed); the header
stamps carry the sample time.

Parameters (all read-only):

* ``output`` (string, required): bag directory to create. An existing path is refused: exit 2.
* ``storage`` (string): ``mcap`` (default) or ``sqlite3``.
* ``flush_period`` (double, s, default 0.1): the writer closes the MCAP chunk and flushes the file
  (sqlite3: commits) this often. It bounds what a SIGKILL loses: the messages of the last
  flush_period plus those still queued. Measured (test/test_recorder.py, 8 topics at 1 kHz, 2-core
  machine at load 5): 34 to 114 ms of messages lost, MCAP and sqlite3 alike; the bag then reads with
  ``dc-servo analyze --allow-truncated`` up to the cut.
* ``queue_size`` (integer, messages, default 200000): bound of the queue between the callbacks and
  the writer thread; messages that find it full are dropped and counted (diagnostics key
  ``dropped_messages``, custom_data ``recorder_dropped``, shutdown report).
* ``discovery_period`` (double, s, default 1.0): how often the graph is polled for new nodes
  (their parameters go into custom_data ``node_parameters``).
* every parameter of the schema (:mod:`dc_servo_friction.core.schema`), normally from the run's
  shared params file (section ``/**``), as every node takes them: they give the bag's custom_data
  ``config``, ``timing_mode`` (``timing.mode``), ``compensation_mode``, ``reference`` and ``gain``.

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
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.metadata import custom_data_for, utc_now_iso
from dc_servo_friction.bag.recording import DEFAULT_FLUSH_PERIOD_S, DEFAULT_QUEUE_SIZE, BagRecorder
from dc_servo_friction.contract import TOPICS, message_class
from dc_servo_friction.core.names import STORAGES
from dc_servo_friction.core.schema import ConfigError
from dc_servo_friction.nodes.common import ServoNode, StopFlag, data_qos, plain, run_node, spin_batch

#: Depth of the subscriptions of diagnostics and clock (their publishers use less; a deep reader costs nothing).
_SMALL_DEPTH = 1000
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


def _descriptor(kind: int, text: str, **extra: Any) -> ParameterDescriptor:
    return ParameterDescriptor(type=kind, description=text, read_only=True, **extra)


class RecorderNode(ServoNode):
    """Raw subscriptions to every contract topic, handed to a BagRecorder."""

    WATCHDOG_FROM_STOP = False  # closing a long bag may take a while; the watchdog starts after it

    def __init__(self) -> None:
        """Declare the parameters, create the bag and subscribe.

        Raises:
            ConfigError: Bad parameter, or the output path exists (exit 2).
        """
        super().__init__("recorder")
        string, double, integer = (
            ParameterType.PARAMETER_STRING,
            ParameterType.PARAMETER_DOUBLE,
            ParameterType.PARAMETER_INTEGER,
        )
        output = self.declare_parameter(
            "output", "", _descriptor(string, "bag directory to create (refused if it exists)")
        ).value
        storage = self.declare_parameter(
            "storage",
            "mcap",
            _descriptor(string, "bag storage", additional_constraints="one of " + ", ".join(STORAGES)),
        ).value
        flush = self.declare_parameter(
            "flush_period",
            DEFAULT_FLUSH_PERIOD_S,
            _descriptor(
                double,
                "writer flush period [s]: bounds what a SIGKILL loses",
                floating_point_range=[FloatingPointRange(from_value=0.001, to_value=60.0, step=0.0)],
            ),
        ).value
        depth = self.declare_parameter(
            "queue_size",
            DEFAULT_QUEUE_SIZE,
            _descriptor(
                integer,
                "bound of the callback-to-writer queue [messages]; overflow is dropped and counted",
                integer_range=[IntegerRange(from_value=100, to_value=100_000_000, step=1)],
            ),
        ).value
        self.discovery_period = self.declare_parameter(
            "discovery_period",
            1.0,
            _descriptor(
                double,
                "graph poll period [s] for the parameters of new nodes",
                floating_point_range=[FloatingPointRange(from_value=0.1, to_value=60.0, step=0.0)],
            ),
        ).value
        if not output:
            msg = "output is not set: expected -p output:=<new bag directory>"
            raise ConfigError(msg)
        if storage not in STORAGES:
            msg = f"storage = {storage!r} is not allowed: expected one of {', '.join(STORAGES)}"
            raise ConfigError(msg)
        self.node_parameters: dict[str, dict[str, Any]] = {
            self.get_fully_qualified_name(): {
                **{k: plain(v) for k, v in self.values.items()},
                "output": output,
                "storage": storage,
                "flush_period": flush,
                "queue_size": depth,
            }
        }
        custom = custom_data_for(
            self.config,
            writer="recorder",
            timing_mode=str(self.values.get("timing.mode", "unknown")),
            start_time=utc_now_iso(),
            node_parameters=self.node_parameters,
        )
        try:
            self.rec = BagRecorder(
                output,
                storage,
                custom,
                flush_period_s=flush,
                queue_size=depth,
                sample_period_ns=round(self.config.control.dt_s * 1e9),
            )
        except BagError as exc:
            raise ConfigError(str(exc)) from None
        self.rec.start()
        self.output = output
        self._qos_known: dict[str, list[Any]] = {}
        self._subs: list[Any] = []
        for topic in TOPICS:
            name = "/clock" if topic.name == "clock" else topic.name
            qos = (
                data_qos()
                if topic.type == "sensor_msgs/msg/JointState"
                else QoSProfile(
                    history=HistoryPolicy.KEEP_LAST,
                    depth=_SMALL_DEPTH,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE,
                )
            )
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

        def on_message(data: bytes) -> None:
            now = time.time_ns()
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

    def loop(self, executor: Any, stop: StopFlag) -> int:
        """Spin until SIGINT/SIGTERM or a write error; then close the bag. Exit 0, or 1 on an error."""
        code = 0
        try:
            while not stop:
                spin_batch(executor, 0.05)  # every message of 50 ms in one call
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

"""An in-process ROS node that records and publishes the system's topics, in a Context of its own.

A :class:`Probe` joins one ROS domain with its own rclpy ``Context`` (never the default one), so a
test or script may hold several, on several domains, next to any other rclpy user. It subscribes
with the nodes' data QoS (reliable, volatile, keep-last 1000) and keeps every message with its
arrival time; it publishes with the same QoS. Every wait has a timeout and spins the probe while
it waits (:meth:`Probe.wait_for`), so messages keep arriving.

    probe = Probe(domain_id)
    states = probe.record("drive/state", JointState)
    probe.wait_for(lambda: len(states) >= 100, 30.0, "100 drive/state samples")
    probe.close()
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from typing import Any

#: QoS depth of the probe's subscriptions and publishers (the nodes' data QoS depth).
DEPTH = 1000
#: QoS depth of ``diagnostics`` (a 1 Hz topic).
DIAGNOSTICS_DEPTH = 100


class Probe:
    """An rclpy node in its own Context on one domain: records topics, publishes on them, waits.

    Attributes:
        context: The probe's own rclpy Context.
        node: Its node (name ``name``), for anything this class does not wrap (services, parameters).
        executor: The executor that spins :attr:`node` during the waits.
        messages: Topic -> every message recorded (the lists :meth:`record` returns).
        arrivals: Topic -> ``time.monotonic()`` [s] of each message's arrival.
        subscriptions: Topic -> its subscription.
    """

    def __init__(self, domain: int, rt_priority: int = 0, name: str = "probe") -> None:
        """Create node ``name`` in a new Context on ``domain``; SCHED_FIFO at ``rt_priority`` while it lives (> 0).

        DDS stays on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless that variable is
        already set. A probe shares its process with others, so it keeps the rmw's own loopback
        participant (:func:`~dc_servo_friction.rosenv.claim_process`).
        SCHED_FIFO applies to every thread of this process, if permitted (else ignored). It is
        reset on fork: the node processes that a test starts once the probe exists run with their
        own scheduling, not at the probe's priority (a lock-step loop inheriting it would keep both
        cores busy at the probe's own priority and starve the test).
        """
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental.events_executor import EventsExecutor

        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.domain = domain
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = EventsExecutor(context=self.context)  # keeps up with 7 kHz of messages
        self.executor.add_node(self.node)
        self.messages: dict[str, list[Any]] = {}
        self.arrivals: dict[str, list[float]] = {}
        self.subscriptions: dict[str, Any] = {}
        self._rt = rt_priority > 0 and _set_scheduler(os.SCHED_FIFO, rt_priority)
        from builtin_interfaces.msg import Time

        from dc_servo_friction.contract import EPOCH_TOPIC
        from dc_servo_friction.nodes.messages import epoch_qos

        #: Every drive epoch received (latched: a probe gets the current one whenever it starts).
        self.epochs = self.record(EPOCH_TOPIC, Time, qos=epoch_qos())

    def __enter__(self) -> Probe:
        """Return the probe (closed on exit)."""
        return self

    def __exit__(self, *_exc: object) -> None:
        """Close the probe."""
        self.close()

    @staticmethod
    def qos(depth: int = DEPTH) -> Any:
        """The nodes' data QoS (reliable, volatile, keep-last) with history ``depth``."""
        from dc_servo_friction.nodes.messages import data_qos

        profile = data_qos()
        profile.depth = depth
        return profile

    def record(self, topic: str, msg_type: Any, qos: Any = None, depth: int = DEPTH) -> list[Any]:
        """Subscribe to ``topic`` and keep every message; return the list, filled while the probe spins.

        ``qos`` (an rclpy QoSProfile) replaces the data QoS of history ``depth``.
        """
        box: list[Any] = self.messages.setdefault(topic, [])
        times = self.arrivals.setdefault(topic, [])

        def keep(msg: Any) -> None:
            box.append(msg)
            times.append(time.monotonic())

        profile = qos if qos is not None else self.qos(depth)
        self.subscriptions[topic] = self.node.create_subscription(msg_type, topic, keep, profile)
        return box

    subscribe = record

    def publisher(self, topic: str, msg_type: Any, depth: int = DEPTH) -> Any:
        """A publisher on ``topic`` with the data QoS."""
        return self.node.create_publisher(msg_type, topic, self.qos(depth))

    def contract_publishers(self) -> dict[str, Any]:
        """A publisher per contract topic, by topic name (``clock`` publishes on ``/clock``)."""
        from dc_servo_friction.contract import EPOCH_TOPIC, TOPICS, message_class
        from dc_servo_friction.nodes.messages import epoch_qos

        pubs = {}
        for t in TOPICS:
            name = "/clock" if t.name == "clock" else t.name
            if t.name == EPOCH_TOPIC:
                pubs[t.name] = self.node.create_publisher(message_class(t.type), name, epoch_qos())
                continue
            depth = DIAGNOSTICS_DEPTH if t.name == "diagnostics" else DEPTH
            pubs[t.name] = self.publisher(name, message_class(t.type), depth)
        return pubs

    def epoch_ns(self) -> int:
        """The newest drive epoch received [ns] (0, lock-step's, before any)."""
        from dc_servo_friction.nodes.messages import time_ns

        return time_ns(self.epochs[-1]) if self.epochs else 0

    def sample_stamps(self, msgs: Iterable[Any]) -> list[int]:
        """Sample times t_k [ns] of stamped messages: their stamps less the newest drive epoch (contract)."""
        epoch = self.epoch_ns()
        return [s - epoch for s in stamps_ns(msgs)]

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin until ``predicate()`` holds.

        Raises:
            AssertionError: Not after ``timeout`` s (the message names ``what``).
        """
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                msg = f"timed out after {timeout:g} s waiting for {what}"
                raise AssertionError(msg)
            self.executor.spin_once(timeout_sec=0.02)

    def wait_matched(self, topics: Iterable[str], timeout: float) -> None:
        """Wait until this probe's own readers of ``topics`` have matched a publisher each.

        A publisher that sees this probe matched may still publish before the probe's reader has
        matched it (discovery is not symmetric); such samples never reach a volatile reader.
        """
        names = list(topics)
        what = f"publishers matched on {names}"
        self.wait_for(lambda: all(self.subscriptions[t].get_publisher_count() > 0 for t in names), timeout, what)

    def wait_nodes(self, names: Iterable[str], timeout: float) -> None:
        """Wait until every node of ``names`` is in this domain's ROS graph."""
        wanted = set(names)
        self.wait_for(lambda: wanted <= set(self.node.get_node_names()), timeout, f"the nodes {sorted(wanted)}")

    def spin_for(self, seconds: float) -> None:
        """Spin (collect messages) for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def diagnostics_of(self, node_name: str) -> list[dict[str, str]]:
        """Key/values of every recorded ``diagnostics`` status of ``node_name`` (plus ``_level``, ``_message``)."""
        out = []
        for arr in self.messages.get("diagnostics", []):
            for st in arr.status:
                if st.name.endswith("/" + node_name) or st.name == node_name:
                    kv = {v.key: v.value for v in st.values}
                    kv["_level"] = str(int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else st.level)
                    kv["_message"] = st.message
                    out.append(kv)
        return out

    def close(self) -> None:
        """Stop the executor, destroy the node, shut the Context down, restore ordinary scheduling."""
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()  # type: ignore[no-untyped-call]
        self.context.try_shutdown()
        if self._rt:
            _set_scheduler(os.SCHED_OTHER, 0)
            self._rt = False


def _set_scheduler(policy: int, priority: int) -> bool:
    """Set the policy of every thread of this process, not inherited by children; False without the permission."""
    if policy != os.SCHED_OTHER:
        policy |= os.SCHED_RESET_ON_FORK
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
    except OSError:
        return False
    return True


def joint_state_msg(stamp_ns: int, position: float, velocity: float, effort: float) -> Any:
    """A ``sensor_msgs/msg/JointState`` of the contract's one joint, stamped ``stamp_ns`` [ns]."""
    from sensor_msgs.msg import JointState

    from dc_servo_friction.contract import JOINT_NAME

    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.name = [JOINT_NAME]
    m.position, m.velocity, m.effort = [position], [velocity], [effort]
    return m


def stamps_ns(msgs: Iterable[Any]) -> list[int]:
    """Header stamps [ns] of messages."""
    return [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs]

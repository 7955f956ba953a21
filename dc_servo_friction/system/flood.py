"""A flood of oversized JointStates on one topic, and the resident memory of a process, for tests and benchmarks.

:class:`Flood` publishes, from a :class:`~dc_servo_friction.system.Probe`, JointStates of the
contract's joint whose ``effort`` carries ``values`` float64 entries (1 000 000: 8 MB) as fast as
one publisher can, reliable keep-last (the nodes' data QoS, with a shallow writer history of its
own: the writer keeps ``depth`` such samples). Between publishes it spins the probe and calls a
sampler (e.g. :func:`rss_mib` of the flooded node), so the probe's other subscriptions
(diagnostics) keep arriving. No rclpy import before a Flood is created.
"""

from __future__ import annotations

import array
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dc_servo_friction.system.probe import Probe

#: Entries of an oversized array: 1 000 000 float64, 8 MB.
OVERSIZED_VALUES = 1_000_000
#: History depth of the flood's writer: each sample it keeps costs ``values`` * 8 bytes in this process.
FLOOD_WRITER_DEPTH = 8
#: Bytes per MiB.
MIB = 1024 * 1024


def rss_mib(pid: int) -> float:
    """Resident memory (VmRSS) of process ``pid`` [MiB], from /proc; NaN once it has gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) * 1024 / MIB
    except OSError:
        pass
    return float("nan")


def oversized_joint_state(values: int = OVERSIZED_VALUES, stamp_ns: int = 0) -> Any:
    """A JointState of the contract's joint stamped ``stamp_ns`` whose effort has ``values`` zeros."""
    from sensor_msgs.msg import JointState

    from dc_servo_friction.contract import JOINT_NAME

    m = JointState()
    m.name = [JOINT_NAME]
    m.effort = array.array("d", bytes(8 * values))
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return m


@dataclass
class Flood:
    """Oversized JointStates on ``topic`` from ``probe``'s node.

    Attributes:
        probe: The probe that publishes (and whose other subscriptions are spun meanwhile).
        topic: The flooded topic (e.g. ``drive/command``).
        values: Entries of the effort array of each message.
        depth: History depth of the flood's writer.
        published: Messages published so far.
    """

    probe: Probe
    topic: str
    values: int = OVERSIZED_VALUES
    depth: int = FLOOD_WRITER_DEPTH
    published: int = 0
    _pub: Any = field(default=None, init=False, repr=False)
    _msg: Any = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        """Create the publisher and the message (published again and again)."""
        from sensor_msgs.msg import JointState

        self._pub = self.probe.publisher(self.topic, JointState, depth=self.depth)
        self._msg = oversized_joint_state(self.values)

    @property
    def message_bytes(self) -> int:
        """Bytes of the effort array of one message."""
        return 8 * self.values

    def wait_matched(self, timeout: float) -> None:
        """Wait until the flooded node's reader matched the flood's writer."""
        self.probe.wait_for(lambda: self._pub.get_subscription_count() > 0, timeout, f"a subscriber on {self.topic}")

    def run(self, seconds: float, sample: Callable[[], None] | None = None, every_s: float = 0.25) -> int:
        """Publish for ``seconds``; every ``every_s`` spin the probe once and call ``sample``; return the count."""
        end = time.monotonic() + seconds
        due = 0.0
        n = 0
        while (now := time.monotonic()) < end:
            self._pub.publish(self._msg)
            n += 1
            if now >= due:
                due = now + every_s
                self.probe.executor.spin_once(timeout_sec=0.0)
                if sample is not None:
                    sample()
        self.published += n
        return n

    def until(self, predicate: Callable[[], bool], timeout: float, what: str, period_s: float = 0.1) -> None:
        """Publish one message every ``period_s`` (spinning the probe between) until ``predicate()`` holds.

        A paced message has the reader to itself while its fragments arrive, so it is delivered
        whole even where a flood's fragments crowd each other out.

        Raises:
            AssertionError: Not after ``timeout`` s (the message names ``what``).
        """
        next_ns = time.monotonic_ns()

        def done_or_publish() -> bool:
            nonlocal next_ns
            if predicate():
                return True
            if time.monotonic_ns() >= next_ns:
                next_ns = time.monotonic_ns() + round(period_s * 1e9)
                self._pub.publish(self._msg)
                self.published += 1
            return False

        self.probe.wait_for(done_or_publish, timeout, what)

    def close(self) -> None:
        """Destroy the flood's publisher (its history goes with it)."""
        self.probe.node.destroy_publisher(self._pub)

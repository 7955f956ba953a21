"""Timing of the ROS system, as pure functions and small state machines (no rclpy).

Sample k of a run is stamped t_k = k dt (sample time since the drive's sample 0, in both timing
modes), so a stamp names a sample exactly (:func:`stamp_ns`, :func:`sample_of`). The semantics are
those of :mod:`dc_servo_friction.core.engine`: the drive publishes sample k at t_k and integrates
[t_k, t_k+1] with the command that answers sample k-1 (one period of computation delay).

* :class:`Schedule`: drift-free absolute deadlines t0 + k dt on a monotonic wall clock, with
  whole missed periods counted and skipped rather than run late.
* :class:`CommandLatch`: what the drive applies at each tick: the command answering k-1 (in time),
  the newest older one held (deadline miss), or 0 V once the newest is older than
  ``command_timeout`` (safe state) until fresh commands return.
* :class:`StampGate`: input validation of stamps: from the past (not newer than the last accepted),
  far future (more than a tolerance ahead), or a restart of the publisher (stamps back to the start).
* :class:`Stats`: percentiles of a timing quantity (jitter, latency) over a diagnostics window and
  over the whole run.
* :class:`TimingParams`: the ``timing.*`` parameters of the schema as one typed, frozen struct.
"""

from __future__ import annotations

import math
import random
from array import array
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum

import numpy as np

from dc_servo_friction.core.kernel import check_period
from dc_servo_friction.core.names import NODE_NAMES
from dc_servo_friction.core.schema import ConfigError, Value, group_values

NS_PER_S = 1_000_000_000


def period_ns(dt_s: float) -> float:
    """Control period dt [s] in ns (a float: 1/3 ms is not an integer number of ns)."""
    check_period(dt_s)
    return dt_s * NS_PER_S


def stamp_ns(k: int, dt_s: float) -> int:
    """Stamp of sample k [ns]: t_k = k dt."""
    return round(k * period_ns(dt_s))


def sample_of(stamp: int, dt_s: float) -> int:
    """Sample index of a stamp [ns] (nearest sample)."""
    return round(stamp / period_ns(dt_s))


def is_sample_stamp(stamp: int, dt_s: float, tolerance_ns: int = 1000) -> bool:
    """True if ``stamp`` [ns] lies within ``tolerance_ns`` of a sample instant k dt, k >= 0."""
    return stamp >= 0 and abs(stamp - stamp_ns(sample_of(stamp, dt_s), dt_s)) <= tolerance_ns


@dataclass
class Schedule:
    """Drift-free schedule of absolute deadlines t0 + k dt [ns] on a monotonic clock.

    Attributes:
        t0_ns: Deadline of sample 0 [ns].
        dt_s: Period [s].
    """

    t0_ns: int
    dt_s: float

    def deadline(self, k: int) -> int:
        """Deadline of sample k [ns]."""
        return self.t0_ns + stamp_ns(k, self.dt_s)

    def overdue(self, k: int, now_ns: int) -> int:
        """Whole periods by which sample k's deadline has passed at ``now_ns`` (0 if in time).

        Sample k is still run if it is less than one period late; otherwise this many samples
        (k, k+1, ...) are skipped so that the loop stays aligned to t0 + k dt.
        """
        late = now_ns - self.deadline(k)
        if late < period_ns(self.dt_s):
            return 0
        return int(late // period_ns(self.dt_s))


class Verdict(Enum):
    """Outcome of :meth:`CommandLatch.latch` for one tick."""

    START = "start"  # sample 0: nothing to answer yet, 0 V (engine: u_-1 = 0)
    IN_TIME = "in_time"  # the command answering k-1 arrived
    LATE = "late"  # deadline miss: the newest command is older; it is held
    SAFE = "safe"  # the newest command is older than the timeout (or none): 0 V
    BLOCKED = "blocked"  # more than one publisher and policy safe_state: 0 V


def tick_key(verdict: Verdict) -> str:
    """The drive's counter of ``verdict`` ticks, as its diagnostics and timing report name it (``ticks_late``)."""
    return f"ticks_{verdict.value}"


def in_time_fraction(counts: Mapping[str, float]) -> float:
    """Share of the drive's ticks after sample 0 whose applied command answered the previous sample.

    Args:
        counts: Tick counts by :func:`tick_key` name (the drive's counters); missing names count 0.

    Returns:
        in time / (in time + late + safe + blocked); NaN before the first such tick.
    """
    ticks = sum(counts.get(tick_key(v), 0.0) for v in Verdict if v is not Verdict.START)
    return counts.get(tick_key(Verdict.IN_TIME), 0.0) / ticks if ticks > 0 else math.nan


#: In-time fraction over the last second from which the drive reports OK; WARN from IN_TIME_WARN, ERROR below.
IN_TIME_OK = 0.99
#: See :data:`IN_TIME_OK`.
IN_TIME_WARN = 0.90
#: What a user can do when the real-time loop misses its deadlines, best first (the first: real-time priority).
REMEDIES = (
    "the composed layout (dc-servo run --layout composed, or ros2 run dc_servo_friction servo)",
    "real-time priority (dc-servo run --rt-priority 20, or timing.rt_priority; needs CAP_SYS_NICE)",
    "lock-step (--timing lockstep)",
    "a lower rate (--set control.rate_hz=500)",
)


def remedies(rt_priority: int, composed: bool = False) -> tuple[str, ...]:
    """:data:`REMEDIES` for a drive at ``rt_priority`` (0: ordinary scheduling), ``composed`` or not: those it lacks."""
    return tuple(
        r for r in REMEDIES if not (composed and "composed" in r) and not (rt_priority > 0 and "priority" in r)
    )


class InTimeWindow:
    """The in-time fraction of the drive's last ``n`` ticks, its diagnostics level and its changes."""

    def __init__(self, n: int, advice: tuple[str, ...] = REMEDIES) -> None:
        """An empty window of ``n`` >= 1 ticks (the rate: one second); ``advice``: the remedies it names."""
        self._ring = bytearray(max(1, n))
        self._advice = advice
        self._i = self._filled = self._in_time = 0
        self._said = 0  # the level last reported by changed()

    def add(self, in_time: bool) -> None:
        """Record one tick (after sample 0)."""
        ring, i = self._ring, self._i
        if self._filled == len(ring):
            self._in_time -= ring[i]
        else:
            self._filled += 1
        ring[i] = 1 if in_time else 0
        self._in_time += ring[i]
        self._i = (i + 1) % len(ring)

    @property
    def size(self) -> int:
        """The window's length in ticks."""
        return len(self._ring)

    @property
    def filled(self) -> int:
        """Ticks in the window."""
        return self._filled

    @property
    def fraction(self) -> float:
        """In-time ticks / ticks in the window (1.0 while empty)."""
        return self._in_time / self._filled if self._filled else 1.0

    def level(self) -> int:
        """0 (OK) from :data:`IN_TIME_OK`, 1 (WARN) from :data:`IN_TIME_WARN`, else 2 (ERROR)."""
        f = self.fraction
        return 0 if f >= IN_TIME_OK else 1 if f >= IN_TIME_WARN else 2

    def describe(self) -> str:
        """One line: the fraction, and the remedies when the loop misses its deadlines."""
        text = f"{100 * self.fraction:.1f} % of the last second's periods in time"
        if self.level() == 0:
            return text
        return f"{text}: the loop misses its deadlines; try {', or '.join(self._advice)}"

    def changed(self) -> int | None:
        """The level if it differs from the one this returned last (starting at OK), else None."""
        level = self.level()
        if level == self._said:
            return None
        self._said = level
        return level


@dataclass
class CommandLatch:
    """The drive's zero-order hold of commands, with deadline misses and the safe state.

    Attributes:
        dt_s: Control period [s].
        timeout_s: A newest command answering a sample older than ``timeout_s`` before the one due
            (k-1) is not applied: 0 V (safe state).
    """

    dt_s: float
    timeout_s: float
    newest_k: int | None = None
    newest_voltage: float = 0.0

    def offer(self, k: int, voltage: float) -> bool:
        """Store a command answering sample k; refused (False) unless it is newer than the stored one."""
        if self.newest_k is not None and k <= self.newest_k:
            return False
        self.newest_k, self.newest_voltage = k, voltage
        return True

    def answered(self, k: int) -> bool:
        """True once a command answering sample ``k`` (or a later one) has arrived."""
        return self.newest_k is not None and self.newest_k >= k

    def reset(self) -> None:
        """Forget the stored command (drive restart)."""
        self.newest_k, self.newest_voltage = None, 0.0

    def latch(self, k: int, blocked: bool = False) -> tuple[float, Verdict]:
        """Return (voltage [V], verdict) to hold over [t_k, t_k+1]."""
        if k == 0:
            return 0.0, Verdict.START
        if blocked:
            return 0.0, Verdict.BLOCKED
        due = k - 1
        if self.newest_k is not None and self.newest_k >= due:
            return self.newest_voltage, Verdict.IN_TIME
        # Age of the newest command relative to the one due; none at all counts from sample 0.
        answered = -1 if self.newest_k is None else self.newest_k
        if (due - answered) * self.dt_s > self.timeout_s:
            return 0.0, Verdict.SAFE
        return self.newest_voltage, Verdict.LATE


class Gate(Enum):
    """Outcome of :meth:`StampGate.check`."""

    OK = "ok"
    DUPLICATE = "duplicate"
    PAST = "past"
    FUTURE = "future"
    RESTART = "restart"


@dataclass
class StampGate:
    """Stamp validation of one input stream (samples stamped k dt).

    A stamp not newer than the last accepted one is from the past, unless it lies within the first
    ``restart_samples`` samples: then the publisher restarted (new run from sample 0) and the
    stream starts over. A stamp more than ``tolerance_s`` ahead of the last accepted one is far
    future; after ``resync`` consecutive far-future stamps that advance by at most ``tolerance_s``
    among themselves the stream is taken to have jumped for real (long outage) and resynchronises.

    Attributes:
        dt_s: Sample period [s].
        tolerance_s: Largest accepted step ahead [s].
        restart_samples: Stamps below this many samples count as a restart when they go back.
        resync: Consecutive consistent far-future stamps that resynchronise the stream.
    """

    dt_s: float
    tolerance_s: float
    restart_samples: int = 10
    resync: int = 5
    last_ns: int | None = None
    _future_last: int | None = None
    _future_count: int = 0

    def check(self, stamp: int) -> Gate:
        """Classify ``stamp`` [ns]; OK and RESTART update the stream's last stamp."""
        if stamp < 0:
            return Gate.PAST
        last = self.last_ns
        if last is None:
            self.last_ns = stamp
            return Gate.OK
        if stamp == last:
            return Gate.DUPLICATE  # the same sample offered again (the lock-step drive re-offers)
        if stamp < last:
            if stamp < stamp_ns(self.restart_samples, self.dt_s):
                self._accept(stamp)
                return Gate.RESTART
            return Gate.PAST
        tol = self.tolerance_s * NS_PER_S
        if stamp - last > tol:
            consistent = self._future_last is not None and 0 < stamp - self._future_last <= tol
            self._future_count = self._future_count + 1 if consistent else 1
            self._future_last = stamp
            if self._future_count >= self.resync:
                self._accept(stamp)
                return Gate.OK
            return Gate.FUTURE
        self._accept(stamp)
        return Gate.OK

    def _accept(self, stamp: int) -> None:
        self.last_ns = stamp
        self._future_last, self._future_count = None, 0

    def reset(self) -> None:
        """Forget the stream (accept any next stamp)."""
        self._accept(0)
        self.last_ns = None


class Stats:
    """A timing quantity (e.g. jitter [s] or latency [s]) over a window and over the whole run.

    The window is what one diagnostics message reports; :meth:`roll` starts the next one. The
    run percentiles come from a uniform reservoir sample of at most ``capacity`` values (Vitter's
    algorithm R, seeded, so runs are repeatable): every value of the run is equally likely to be
    kept, and memory stays at ``8 * capacity`` bytes however long the run (0.5 MiB by default).
    The run maximum is exact.
    """

    def __init__(self, capacity: int = 65_536) -> None:
        """Create empty statistics holding at most ``capacity`` run values."""
        if capacity < 1:
            msg = f"capacity = {capacity!r} is out of range: expected >= 1 values"
            raise ValueError(msg)
        self.capacity = capacity
        self._window = array("d")
        self._run = array("d")
        self._n = 0
        self._rng = random.Random(0)
        self.run_max = -math.inf

    def add(self, value: float) -> None:
        """Record one value."""
        self._window.append(value)
        if len(self._run) < self.capacity:
            self._run.append(value)
        else:
            j = self._rng.randrange(self._n + 1)
            if j < self.capacity:
                self._run[j] = value
        self._n += 1
        self.run_max = max(self.run_max, value)

    @property
    def count(self) -> int:
        """Values recorded over the whole run."""
        return self._n

    @staticmethod
    def _summary(values: array[float]) -> dict[str, float]:
        if not values:
            return {"n": 0.0, "p50": math.nan, "p99": math.nan, "max": math.nan}
        a = np.frombuffer(values, dtype=float)
        p50, p99 = np.percentile(a, [50.0, 99.0])
        return {"n": float(a.size), "p50": float(p50), "p99": float(p99), "max": float(a.max())}

    def window(self) -> dict[str, float]:
        """n, p50, p99 and max of the current window."""
        return self._summary(self._window)

    def run(self) -> dict[str, float]:
        """n, p50, p99 and max over the whole run (max is exact, percentiles from the kept values)."""
        out = self._summary(self._run)
        out["n"] = float(self._n)
        if self._n:
            out["max"] = self.run_max
        return out

    def roll(self) -> None:
        """Start a new window."""
        self._window = array("d")


@dataclass(frozen=True)
class TimingParams:
    """The ``timing.*`` parameters (:mod:`dc_servo_friction.core.schema` has each one's meaning and range).

    A node builds it once from its parameter values and again only after a parameter change, so its
    loops read typed attributes and never a parameter by name.

    Attributes:
        mode: ``realtime`` or ``lockstep``.
        command_timeout: Realtime drive: age of the newest command that gives the safe state [s].
        min_in_time: Realtime drive: in-time fraction of the last second below which it applies 0 V.
        drive_state_subscribers: Drive: matched drive/state subscriptions to wait for.
        wait_subscribers: Matched subscriptions each data topic waits for.
        model_lead: Model: samples published ahead of the newest drive sample.
        follower_max_lag: Realtime followers: samples they may fall behind the drive.
        rt_priority: SCHED_FIFO priority (0: ordinary scheduling).
        phase: Realtime followers: publish delay after the drive's sample [periods].
        model_timeout: Lock-step controller: wait for model/state [s].
        busy_wait: Realtime drive: spin without sleeping this long before each deadline [s].
        stamp_tolerance: Inputs: how far ahead of the newest accepted stamp a stamp may be [s].
        clock_divider: Lock-step drive: /clock every this many samples.
        multiple_publishers: Drive: ``safe_state`` or ``first_wins`` with two command publishers.
        peer_log_period: Period of the "waiting for" log [s].
        diagnostics_period: Period of the diagnostics topic [s].
        stop_timeout: Longest shutdown before the watchdog ends the process [s].
        lockstep_peers: Lock-step: the other nodes of the run (the drive waits for them; all for the recorder).
        start_timeout: Drive: longest wait for its peers before it gives up [s].
        settle: Drive: discovery settling time after all peers matched [s].
        exit_when_done: Reference: exit 0 after the last sample.
    """

    mode: str
    command_timeout: float
    min_in_time: float
    drive_state_subscribers: int
    wait_subscribers: int
    model_lead: int
    follower_max_lag: int
    rt_priority: int
    phase: float
    model_timeout: float
    busy_wait: float
    stamp_tolerance: float
    clock_divider: int
    multiple_publishers: str
    peer_log_period: float
    diagnostics_period: float
    stop_timeout: float
    lockstep_peers: str
    start_timeout: float
    settle: float
    exit_when_done: bool

    @property
    def lockstep(self) -> bool:
        """True in ``lockstep`` timing mode."""
        return self.mode == "lockstep"

    @property
    def peers(self) -> tuple[str, ...]:
        """The node names of ``lockstep_peers``."""
        return tuple(self.lockstep_peers.replace(",", " ").split())

    def __post_init__(self) -> None:
        """Refuse a ``lockstep_peers`` entry that is not a node of the system (or is the drive)."""
        allowed = [n for n in NODE_NAMES if n != "drive"]
        unknown = [n for n in self.peers if n not in allowed]
        if unknown:
            msg = (
                f"timing.lockstep_peers = {self.lockstep_peers!r}: {', '.join(unknown)} is not a peer of the drive "
                f"(expected names among {', '.join(allowed)})"
            )
            raise ConfigError(msg)

    @staticmethod
    def from_values(values: Mapping[str, Value]) -> TimingParams:
        """Take the ``timing.*`` entries of ``values`` (validated; missing keys take the schema defaults).

        Raises:
            ConfigError: A value is out of its range.
        """
        return TimingParams(**group_values(values, "timing"))  # type: ignore[arg-type]

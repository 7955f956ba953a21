"""How a real-time loop that misses deadlines degrades: in-time fraction, its levels and remedies, stale samples.

The loop has one period of computation delay by design (core.engine): the command applied over
[t_k, t_k+1] answers sample k-1. A period whose command answers an older sample ("late") adds delay
the controller was not designed for; a held stale command acts as that delay, and enough of it
makes the position swing to many times the reference amplitude. Three rules bound that:

* The drive measures the **in-time fraction** (share of periods whose applied command answered the
  previous sample) over the last second (:class:`InTimeWindow`) and raises its diagnostics level by
  :func:`level_for` (OK from :data:`IN_TIME_OK`, WARN from :data:`IN_TIME_WARN`, else ERROR); its
  message names the remedies (:data:`REMEDIES`).
* The controller does not answer a drive sample that is already more than one period old when it
  arrives (:class:`SampleAge`): its answer could only arrive after its deadline and act as extra
  delay. Dropping it (counted ``stale_states``) also empties a backlog of queued samples at once, so
  the next fresh sample is answered in time.
* Without a fresh command for ``timing.command_timeout`` the drive applies 0 V (safe state): with
  no answer in time, no control law can keep the loop stable, so it stops driving and says so.
"""

from __future__ import annotations

#: In-time fraction over the last second at and above which the drive reports OK.
IN_TIME_OK = 0.99
#: At and above this (below :data:`IN_TIME_OK`): WARN; below it: ERROR.
IN_TIME_WARN = 0.90
#: What a user can do when the loop misses its deadlines, best first.
REMEDIES = (
    "run the loop nodes in one process (dc-servo run --layout composed, or ros2 run dc_servo_friction servo)",
    "give the loop real-time priority (--rt-priority 80, needs CAP_SYS_NICE or an rtprio limit)",
    "run deterministically in lock-step (--timing lockstep)",
    "lower the rate (--set control.rate_hz=500)",
)


def level_for(in_time_fraction: float) -> int:
    """Diagnostics level (0 OK, 1 WARN, 2 ERROR) of an in-time fraction (see the module docstring)."""
    if in_time_fraction >= IN_TIME_OK:
        return 0
    return 1 if in_time_fraction >= IN_TIME_WARN else 2


def remedy_text() -> str:
    """The remedies as one line."""
    return "; or ".join(REMEDIES)


class InTimeWindow:
    """The in-time fraction over the last ``n`` periods (a ring of booleans with a running count)."""

    def __init__(self, n: int) -> None:
        """An empty window of ``n`` periods (n >= 1)."""
        if n < 1:
            msg = f"InTimeWindow: n = {n}, expected >= 1"
            raise ValueError(msg)
        self._ring = bytearray(n)
        self._i = 0
        self._filled = 0
        self._in_time = 0

    def add(self, in_time: bool) -> None:
        """Record one period."""
        v = 1 if in_time else 0
        ring, i = self._ring, self._i
        if self._filled == len(ring):
            self._in_time -= ring[i]
        else:
            self._filled += 1
        ring[i] = v
        self._in_time += v
        self._i = (i + 1) % len(ring)

    @property
    def fraction(self) -> float:
        """In-time periods / periods in the window (1.0 while empty)."""
        return self._in_time / self._filled if self._filled else 1.0


class SampleAge:
    """Age of a real-time drive sample on arrival [ns], without a clock shared with the drive.

    The drive publishes sample k (stamp k dt) at t0 + k dt of the monotonic clock, which every
    process of one machine shares. Receive time minus stamp is then t0 plus the delivery delay;
    its smallest value so far estimates t0 plus the fastest delivery, so the age is the delay of
    this sample beyond the fastest one. :meth:`reset` after a drive restart (a new t0).
    """

    def __init__(self) -> None:
        """No sample seen yet."""
        self.offset_ns: int | None = None

    def age_ns(self, stamp_ns: int, recv_ns: int) -> int:
        """The age of a sample stamped ``stamp_ns`` received at monotonic ``recv_ns`` (0 for the fastest)."""
        off = recv_ns - stamp_ns
        if self.offset_ns is None or off < self.offset_ns:
            self.offset_ns = off
        return off - self.offset_ns

    def reset(self) -> None:
        """Forget the offset (the drive restarted)."""
        self.offset_ns = None

"""How a real-time loop that misses deadlines degrades: the in-time fraction, its levels and the remedies.

The loop has one period of computation delay by design (core.engine): the command applied over
[t_k, t_k+1] answers sample k-1. A period whose command answers an older sample ("late") adds delay
the controller was not designed for; a held stale command acts as that delay, and enough of it
makes the position swing to many times the reference amplitude. The rules:

* The drive measures the **in-time fraction** (share of periods whose applied command answered the
  previous sample) over the last second (:class:`InTimeWindow`) and raises its diagnostics level by
  :func:`level_for` (OK from :data:`IN_TIME_OK`, WARN from :data:`IN_TIME_WARN`, else ERROR); its
  message names the remedies (:data:`REMEDIES`).
* The controller answers every sample it gets; the drive holds a late command (it answers an
  older sample than k-1) and counts the period as a deadline miss.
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

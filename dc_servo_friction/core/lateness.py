"""What the real-time drive does when commands keep arriving late: 0 V rather than a loop with extra delay.

A command that misses its deadline is held (core.timing.CommandLatch), so the plant runs on the command
of an older sample: to the loop, extra delay. The gain is scheduled for one period of delay
(core.schedule, core.loop); a loop whose commands are late most of the time has several, loses its
phase margin and swings (measured under a CPU hog with five ordinary-scheduled processes: to 70 times the
reference amplitude, docs/timing.md). A command arriving late cannot be made in time, and nothing in the
drive can tell a stale command that is still harmless from one that is not, so when the last second's
in-time fraction falls below ``timing.min_in_time`` the drive applies 0 V (its safe state) and says so,
and it resumes once the fraction is :data:`RESUME_MARGIN` above that again. The default, 0.5, leaves
alone a loop that misses some deadlines (held one period, a command costs a few degrees of phase at
crossover) and stops one that misses most of them (measured: 5-13 % in time under the hog). Without an integrator the
controller needs no reset for it: its compensation works on the voltage the drive reports it applied.

Pure: no rclpy. The drive feeds it the same window as its diagnostics (core.timing.InTimeWindow).
"""

from __future__ import annotations

from dc_servo_friction.core.timing import InTimeWindow

#: A degraded drive resumes once the last second's in-time fraction is this far above ``timing.min_in_time``.
RESUME_MARGIN = 0.05
#: The window must hold this share of its ticks (a tenth of a second) before it can degrade the loop.
MIN_FILL = 0.1


class LateGuard:
    """0 V while too few of the last second's commands were in time (see the module docstring).

    Attributes:
        min_in_time: ``timing.min_in_time``: the fraction below which the drive degrades (0: never).
        active: True while the drive applies 0 V for it.
    """

    def __init__(self, min_in_time: float) -> None:
        """A guard that is not active, for a threshold ``min_in_time`` in [0, 1]."""
        self.min_in_time = min_in_time
        self.active = False

    def update(self, window: InTimeWindow) -> bool | None:
        """Take the window's fraction after a tick; return the new state when it changed, else None."""
        if self.min_in_time <= 0.0 or window.filled < MIN_FILL * window.size:
            return None
        f = window.fraction
        if not self.active and f < self.min_in_time:
            self.active = True
            return True
        if self.active and f >= min(1.0, self.min_in_time + RESUME_MARGIN):
            self.active = False
            return False
        return None

    def resume_at(self) -> float:
        """The in-time fraction from which a degraded drive resumes."""
        return min(1.0, self.min_in_time + RESUME_MARGIN)

    def line(self, k: int, window: InTimeWindow, advice: tuple[str, ...]) -> str:
        """The log line of a change at sample ``k`` (entering names ``advice``, the remedies)."""
        got = f"{100 * window.fraction:.1f} % of the last second's commands in time"
        if not self.active:
            return f"leaving the degraded state at sample {k}: {got}; the commands apply again"
        return (
            f"DEGRADED at sample {k}: {got}, below timing.min_in_time = {self.min_in_time:g}: 0 V until "
            f"{100 * self.resume_at():.0f} % (held late commands would act as extra delay and the loop could "
            f"swing); try {', or '.join(advice)}"
        )

"""A second source on a stream of per-sample answers, caught per sample (no rclpy).

Every command on ``drive/command`` answers one drive sample, and the controller answers each sample
once, in order, on one reliable (in-order) stream. So an answer for a sample that already has one
(duplicate) or for an older one (past) comes from a second source: another controller, a replayed
bag, a rogue publisher. :class:`SourceGuard` marks the stream as having two sources from the first
such answer on, until :data:`HOLD_SAMPLES` ticks have passed without one; the drive applies 0 V
while it is marked (``timing.multiple_publishers = safe_state``). The controller's answer of
sample j is due at tick j+1: a second answer for j that arrives before that tick blocks it, so a
second source's command is applied only where it came first and the other answer after the tick.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Samples after the newest second answer during which the stream still counts as two sources.
HOLD_SAMPLES = 2


@dataclass
class SourceGuard:
    """Tracks second answers (duplicate or past) on one stream of per-sample answers.

    Attributes:
        last_seen_k: Newest sample the drive had published when the last second answer arrived
            (the next tick is ``last_seen_k + 1``), None if none yet.
        second_answers: Second answers seen over the run.
    """

    last_seen_k: int | None = None
    second_answers: int = 0

    def second_answer(self, published_k: int) -> None:
        """Record a duplicate or past answer that arrived while sample ``published_k`` was the newest."""
        self.second_answers += 1
        last = self.last_seen_k
        self.last_seen_k = published_k if last is None else max(last, published_k)

    def two_sources(self, tick: int) -> bool:
        """True during the :data:`HOLD_SAMPLES` ticks after the last second answer."""
        if self.last_seen_k is None:
            return False
        return tick - self.last_seen_k <= HOLD_SAMPLES

    def reset(self) -> None:
        """Forget the history (drive restart)."""
        self.last_seen_k = None

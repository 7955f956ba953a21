"""The drive's watch for a second source on ``drive/command``, with its log lines (core.sources is the rule).

Every tick it reads the number of matched publishers (a few microseconds, kept by the middleware) and
asks core.sources.SourceGuard whether a second answer for a sample arrived recently; either makes the
stream "two sources" (ERROR; ``timing.multiple_publishers`` says what the drive applies meanwhile).
"""

from __future__ import annotations

from typing import Any

from dc_servo_friction.core.sources import SourceGuard


class CommandSources:
    """Matched publishers and second answers on drive/command, logged at each change.

    Attributes:
        guard: The per-sample rule (core.sources.SourceGuard); the command callback reports second answers to it.
        two: True while the stream has a second source.
        publishers: Matched publishers at the last tick.
    """

    def __init__(self, logger: Any) -> None:
        """A watch that logs to ``logger`` (the drive's)."""
        self.guard = SourceGuard()
        self.two = False
        self.publishers = 0
        self._log = logger

    def tick(self, k: int, publishers: int, policy: str) -> bool:
        """Take tick ``k`` with ``publishers`` matched writers; return whether there are two sources."""
        if publishers > 1 and publishers != self.publishers:
            self._log.error(f"{publishers} publishers on drive/command at sample {k} (two controllers?)")
        self.publishers = publishers
        two = publishers > 1 or self.guard.two_sources(k)
        if two != self.two:
            self.two = two
            if two:
                self._log.error(
                    f"a second source on drive/command at sample {k} ({publishers} publishers, "
                    f"{self.guard.second_answers} second answers so far): behaviour "
                    f"timing.multiple_publishers = {policy}"
                )
            else:
                self._log.info(f"one source on drive/command again at sample {k}")
        return two

"""When the controller resumes from the present state: the gap rule shared by the node and the fault injection.

The drive holds the newest command through a deadline miss and applies 0 V once it is older than
``timing.command_timeout`` (:class:`~dc_servo_friction.core.timing.CommandLatch`). A controller that
answered sample j and next receives sample k left the drive without a fresh command for the
k - j - 1 samples in between: if they outlast the timeout, the drive went to the safe state meanwhile
and the plant moved on without the controller, so its filter states describe a past that no longer
holds and it resumes from the present sample
(:meth:`~dc_servo_friction.core.controller.PositionController.resume`). A shorter gap (the drive
skipped a period under load) was bridged by the held command; the controller then continues.
"""

from __future__ import annotations


def resumes_after(last_k: int, k: int, dt_s: float, timeout_s: float) -> bool:
    """True if sample k, after the answered sample ``last_k``, follows a gap the drive spent in the safe state.

    Args:
        last_k: Newest sample the controller answered (negative: none yet, no gap).
        k: The sample it received now.
        dt_s: Control period [s].
        timeout_s: The drive's ``timing.command_timeout`` [s].
    """
    return last_k >= 0 and (k - last_k - 1) * dt_s > timeout_s

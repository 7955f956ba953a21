"""When a live parameter change applies: the same sample boundary on every node (no rclpy).

The controller owns the loop keys that the model shares (nodes.owner). A change of them must take effect on
both at the same sample, or the no-load model and the controller would run different loops for a while. The
rule, of the contract: a change applies from the first sample stamped more than :data:`SWITCH_MARGIN`
periods after the stamp of the controller's ``/parameter_events`` message that announces it; for a change
that both nodes prepare off the loop (any change of a running real-time loop: nodes.offloop) or that needs a
new gain decision (a whole-loop check) more than :data:`SWITCH_LEAD_S`, the time that work has. Both nodes
read that one message (the controller its own, when it comes back), so both take the same sample unless the
message reaches one of them only after that sample; each then applies the change from its next sample. Until
its own message is back, the controller holds the sample of its clock when it accepted the set, which is a
little later. In real time the stamps are ROS time, the clocks' time base. In lock-step the clocks
(``use_sim_time``) follow ``/clock``, which the drive publishes every ``timing.clock_divider`` samples; a
change that lies in the past then applies from the next sample of each node.
"""

from __future__ import annotations

from dc_servo_friction.core.timing import period_ns, stamp_ns


def first_sample_after(t_ns: int, dt_s: float) -> int:
    """The first sample k whose sample time t_k is later than ``t_ns`` [ns] (0 for a negative time)."""
    if t_ns < 0:
        return 0
    k = int(t_ns // period_ns(dt_s))
    while stamp_ns(k, dt_s) <= t_ns:
        k += 1
    while k > 0 and stamp_ns(k - 1, dt_s) > t_ns:
        k -= 1
    return k


#: A live parameter change applies from the first sample stamped more than this many periods after
#: the change: the time its ``/parameter_events`` message has to reach the nodes that follow it.
SWITCH_MARGIN = 2

#: A change prepared off the loop, or one that needs a new gain decision (a whole-loop check; nodes.offloop),
#: applies from the first sample stamped more than this long [s] after it: the time that work has, on every node.
SWITCH_LEAD_S = 1.0


def switch_sample(change_ns: int | None, newest: int, dt_s: float, *, checked: bool = False) -> int:
    """The sample from which a live parameter change applies (the controller and the model alike).

    Args:
        change_ns: Sample time of the change [ns] (its stamp less the drive's epoch); None if unknown.
        newest: The newest sample the node has taken (-1 before the first).
        dt_s: Period [s].
        checked: The change takes the long lead :data:`SWITCH_LEAD_S` (nodes.offloop.plan_check).

    Returns:
        The first sample stamped more than :data:`SWITCH_MARGIN` periods (``checked``: more than
        :data:`SWITCH_LEAD_S`, and at least that margin) after the change; but never a sample
        already taken, and the next one (``newest + 1``) when the change is unknown or lies more
        than a second beyond that (a stamp on another clock).
    """
    after = newest + 1
    if change_ns is None:
        return after
    margin_ns = stamp_ns(SWITCH_MARGIN, dt_s)
    lead_ns = max(margin_ns, round(SWITCH_LEAD_S * 1e9)) if checked else margin_ns
    k = first_sample_after(change_ns + lead_ns, dt_s)
    return k if after <= k <= after + round((1.0 + (lead_ns - margin_ns) * 1e-9) / dt_s) else after

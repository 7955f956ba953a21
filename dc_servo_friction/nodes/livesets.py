"""Live parameter sets of a running real-time loop: checked off the loop, taken at a sample boundary.

A ``ros2 param set`` reaches the node's parameter service at any moment of a period, and rclpy runs
the whole set there, inside the executor: the validation of the new values and the node's check of
them (the gain decision's inputs, and for a new loop whether any positive gain meets the margins)
cost milliseconds of Python. Run at a random moment, that work delays the next drive sample's answer,
and a command misses its deadline. So while a node's real-time loop runs (:meth:`ServoNode.defers_sets
<dc_servo_friction.nodes.base.ServoNode.defers_sets>`), a set is done in three steps, each at a
sample boundary of the node (:meth:`LiveSets.slot`: the controller right after it published a
command, the model after its samples, the drive after its chores), where a period of slack follows:

1. The set's service call is queued, its response held back (the callback returns at once).
2. At the next boundary the validation and the node's check run in the worker process
   (nodes.offloop: :func:`check_set`); only their arguments are pickled in the loop. A process
   without workers (the drive's or the reference's alone: their checks are short) runs them at
   the boundary of step 3 instead, not in a thread beside the loop.
3. At the first boundary after the worker's answer, rclpy's own set runs with that answer, without
   computing it again (:meth:`LiveSets.take`), the node accepts or refuses it as at start-up, and the
   response goes out. A set that the check refuses is refused with its reason, as before.

Several parameters on the non-atomic service (``ros2 param load``) are set one at a time, as rclpy
sets them, each checked off the loop from the values the ones before it left; the reply, one result per
parameter, goes out after the last.

The reply therefore comes some periods later (a few milliseconds), and only the cheap bookkeeping
of rclpy and the node runs in the loop. A change from a node's owner (nodes.owner), which comes on
``/parameter_events``, takes the same path. Where the loop gives no boundary for :data:`STALL_NS`
(the drive stopped), :meth:`LiveSets.poll` in the node's loop takes the set; outside a real-time loop
(before it starts, in lock-step) sets run at once, as rclpy runs them.

The set's response is held back by the service object itself: rclpy's executors (the EventsExecutor
and the wait-set executors) call the service's ``send_response`` with what the callback returned, so
the callback returns a marker and ``send_response``, replaced on the two set services, keeps the
header that the later response needs.
"""

from __future__ import annotations

import functools
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter

from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import Value
from dc_servo_friction.core.timing import TimingParams
from dc_servo_friction.nodes.offloop import Job, has_worker, off_loop
from dc_servo_friction.nodes.parameters import changed_values

if TYPE_CHECKING:
    from dc_servo_friction.nodes.base import ServoNode

#: A queued set that its loop has given no sample boundary for this long is taken in the node's loop [ns].
STALL_NS = 50_000_000
#: The services whose calls are held until a sample boundary.
SET_SERVICES = ("set_parameters", "set_parameters_atomically")
#: What a node's check needs besides the new Config: a module-level function and its other arguments.
CheckSpec = tuple[Callable[..., Any] | None, tuple[Any, ...]]


class _Held:
    """The marker a held set's callback returns in place of its response."""


_HELD = _Held()


@dataclass(frozen=True)
class Checked:
    """A set checked off the loop: the node's new values, their Config and timing, and what its check keeps."""

    values: dict[str, Value]
    config: Config
    timing: TimingParams
    kept: Any


def check_set(
    values: Mapping[str, Value],
    changes: Sequence[Parameter],
    config: Config,
    check: Callable[..., Any] | None,
    state: tuple[Any, ...],
) -> Checked:
    """What the node's set callback computes for ``changes`` (run off the loop).

    Raises:
        ConfigError: The set is refused, with the reason (as in the callback).
    """
    new, cfg = changed_values(values, changes, config)
    return Checked(new, cfg, TimingParams.from_values(new), None if check is None else check(cfg, *state))


def _refused(response: Any, n: int, reason: str) -> Any:
    """``response`` of a set service (``SetParameters``: one result per parameter), refused with ``reason``."""
    if hasattr(response, "results"):
        response.results = [SetParametersResult(successful=False, reason=reason) for _ in range(n)]
    else:
        response.result = SetParametersResult(successful=False, reason=reason)
    return response


def _key(params: Sequence[Parameter]) -> tuple[tuple[str, str], ...]:
    return tuple((p.name, repr(p.value)) for p in params)


class _Set:
    """One queued set: its parameters, how to carry it out, and its check off the loop."""

    def __init__(self, params: Sequence[Parameter], carry_out: Callable[[], object], header: list[Any] | None) -> None:
        self.key = _key(params)
        self.params = list(params)
        self.carry_out = carry_out
        self.header = header  # a service call's request header, once its callback returned
        self.since = time.monotonic_ns()
        self.job: Job[Checked] | None = None
        self.snapshot: tuple[Any, ...] = ()


class LiveSets:
    """The queue of a node's live sets (see the module docstring)."""

    def __init__(self, node: ServoNode) -> None:
        """Hold back the node's set services' responses while its real-time loop runs."""
        self.node = node
        self.queue: deque[_Set] = deque()
        self._taking: _Set | None = None
        self._slot_ns = 0  # monotonic time of the last sample boundary [ns]
        self._last_call: _Set | None = None
        # rclpy names them relative to the namespace ("controller/set_parameters": rclpy.parameter_service)
        names = {f"{prefix}/{s}" for s in SET_SERVICES for prefix in (node.get_name(), node.get_fully_qualified_name())}
        for srv in node.services:
            if srv.srv_name in names:
                self._hold(srv)

    def _hold(self, srv: Any) -> None:
        run, send = srv.callback, srv.send_response
        each = srv.srv_name.endswith("/set_parameters")  # one set per parameter (``ros2 param load``), else atomic

        def callback(request: Any, response: Any) -> Any:
            if not self.node.defers_sets() or not request.parameters:
                return run(request, response)
            header: list[Any] = []  # filled by send_response, right after this returns
            params = [Parameter.from_parameter_msg(p) for p in request.parameters]

            def answer() -> None:
                try:
                    done = run(request, response)
                except Exception as exc:  # in the loop now: answer the caller, never end the loop
                    done = _refused(response, len(params), self._failed(exc))
                send(done, header[0])

            def one(param: Parameter, last: bool) -> None:
                # rclpy's SetParameters service: each parameter set on its own, one result each.
                try:
                    result = self.node.set_parameters_atomically([param])
                except ParameterNotDeclaredException as exc:
                    result = SetParametersResult(successful=False, reason=str(exc))
                except Exception as exc:  # in the loop now: answer the caller, never end the loop
                    result = SetParametersResult(successful=False, reason=self._failed(exc))
                response.results.append(result)
                if last:
                    send(response, header[0])

            if each:  # each parameter checked off the loop in turn, from the values the ones before left
                for i, param in enumerate(params):
                    item = self.submit([param], functools.partial(one, param, i == len(params) - 1), header=header)
            else:
                item = self.submit(params, answer, header=header)
            self._last_call = item
            return _HELD

        def send_response(response: Any, header: Any) -> None:
            item = self._last_call
            if response is _HELD and item is not None and item.header is not None:
                item.header.append(header)
                self._last_call = None
                return
            send(response, header)

        srv.callback = callback
        srv.send_response = send_response

    def _failed(self, exc: Exception) -> str:
        """Log a set that failed in the loop; the reason its reply gives."""
        reason = f"the set failed: {type(exc).__name__}: {exc}"
        self.node.get_logger().error(f"parameter {reason}")
        return reason

    def submit(
        self, params: Sequence[Parameter], carry_out: Callable[[], object], *, header: list[Any] | None = None
    ) -> _Set:
        """Queue a set of ``params``; ``carry_out`` does it (rclpy's set, the response) at a sample boundary.

        ``header``: a service call's, kept by its ``send_response`` (the set waits for it).
        """
        item = _Set(params, carry_out, header)
        self.queue.append(item)
        return item

    def slot(self) -> None:
        """A sample boundary (a period of slack follows): one step of the oldest set (module docstring)."""
        self._slot_ns = time.monotonic_ns()
        if self.queue:
            self._step(self.queue[0], wait=True)

    def poll(self, now_ns: int) -> None:
        """From the node's loop: take a set that its loop leaves waiting (stalled, or no longer real time)."""
        if not self.queue:
            return
        item = self.queue[0]
        if not self.node.defers_sets():
            self._step(item, wait=False)
        elif now_ns - max(item.since, self._slot_ns) > STALL_NS:  # no boundary came for that long
            item.since = now_ns
            self._step(item, wait=True)

    def _step(self, item: _Set, *, wait: bool) -> None:
        if item.header is not None and not item.header:
            return
        # Without a worker process (the drive's, the reference's) the check runs here, at this boundary: in a
        # thread it would hold the interpreter's lock beside the loop (nodes.offloop).
        fresh = item.job is None or (item.job.done() and not self._valid(item))
        if wait and fresh and has_worker("check"):
            # (Again if the node changed meanwhile, e.g. an earlier change switched: checked from the present.)
            check, state = self.node.check_spec()
            item.snapshot = (self.node.values, self.node.config, state)
            item.job = off_loop(check_set, self.node.values, item.params, self.node.config, check, state, lane="check")
            return
        if wait and item.job is not None and not item.job.done():
            return
        self.queue.popleft()
        self._taking = item
        try:
            item.carry_out()
        finally:
            self._taking = None

    def _valid(self, item: _Set) -> bool:
        """Whether the node's values, Config and check arguments are still those ``item`` was checked from."""
        values, config, state = item.snapshot
        node = self.node
        return values is node.values and config is node.config and state == node.check_spec()[1]

    def take(self, params: Sequence[Parameter]) -> Job[Checked] | None:
        """The check done off the loop for the set of ``params`` being carried out, if still valid (else None).

        Valid while the node's values, Config and check arguments are those it was computed from.
        """
        item = self._taking
        if item is None or item.job is None or not item.job.done() or item.key != _key(params):
            return None
        return item.job if self._valid(item) else None

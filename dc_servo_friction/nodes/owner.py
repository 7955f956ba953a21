"""One owner for shared keys: a node takes the values of the node that owns them (the model, the controller's).

The model's no-load loop is the controller's loop without load, so the two must run with the same
experiment values. The controller owns them (:data:`~dc_servo_friction.core.schema.OWNERS`):

* At start the model asks the controller's parameter service for them, once it is up, and takes
  them (in ``model_following``, where the controller uses the model's samples, it waits for them
  before it follows the drive).
* Each change the controller accepts is published on ``/parameter_events``; the model takes the
  same values at once, through its own checks (:meth:`OwnerFollow.adopt`), and applies them from the
  sample the controller applies them from (core.switch; the event's stamp gives it).
* A ``ros2 param set`` of one of these keys on the model itself is refused, naming the owner.

Read-only keys (the rate) cannot follow a running node: where they differ at start, the model says so
and keeps its own.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import ParameterEvent
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_parameter_events

from dc_servo_friction.core.schema import SPECS, Value
from dc_servo_friction.nodes.messages import time_ns

#: How often a node asks whether the owner's parameter services are up [ns].
POLL_NS = 200_000_000

if TYPE_CHECKING:
    from rclpy.task import Future

    from dc_servo_friction.nodes.base import ServoNode


def qualified(namespace: str, name: str) -> str:
    """The fully qualified name of node ``name`` in ``namespace`` ("/" or "/axis1")."""
    return f"{namespace.rstrip('/')}/{name}"


class OwnerFollow:
    """Keeps ``keys`` of ``node`` at the values of the node ``owner`` in the same namespace.

    Attributes:
        owner: The owner's fully qualified name.
        synced: The owner's start values were taken (or found equal).
    """

    def __init__(self, node: ServoNode, owner: str, keys: Iterable[str]) -> None:
        """Subscribe to ``/parameter_events`` and prepare a client of the owner's parameter services."""
        self.node = node
        self.owner = qualified(node.get_namespace(), owner)
        self.keys = tuple(keys)
        self._settable = tuple(k for k in self.keys if not SPECS[k].read_only)
        self.synced = False
        self._applying = False
        #: While a change of the owner is applied: the ROS time of the change [ns] (None otherwise).
        self.change_stamp_ns: int | None = None
        self._future: Future | None = None
        self._polled_ns = 0
        self._client = AsyncParameterClient(node, self.owner)
        self._sub = node.create_subscription(
            ParameterEvent, "/parameter_events", self._on_event, qos_profile_parameter_events
        )

    def refusal(self, names: Iterable[str]) -> str | None:
        """Why a set of ``names`` on this node is refused (one of them is the owner's), or None."""
        if self._applying:
            return None
        owned = [n for n in names if n in self.keys]
        if not owned:
            return None
        return (
            f"{', '.join(owned)}: owned by {self.owner} (the {self.node.get_name()} follows it); "
            f"set {'it' if len(owned) == 1 else 'them'} on {self.owner}"
        )

    def poll(self) -> None:
        """Ask the owner for its values once its parameter services are up (one request)."""
        if self.synced or self._future is not None:
            return
        now = time.monotonic_ns()
        if now - self._polled_ns < POLL_NS:
            return
        self._polled_ns = now
        if not self._client.services_are_ready():
            return
        self._future = self._client.get_parameters(list(self.keys))
        self._future.add_done_callback(self._on_values)

    def _on_values(self, future: Future) -> None:
        try:
            response: Any = future.result()
        except Exception as exc:  # the owner left before it answered: ask again later
            self.node.get_logger().warning(f"could not get {self.owner}'s values: {exc}")
            self._future = None
            return
        values = {k: parameter_value_to_python(v) for k, v in zip(self.keys, response.values, strict=False)}
        fixed = {k: v for k, v in values.items() if SPECS[k].read_only and v is not None and v != self.node.values[k]}
        for key, value in fixed.items():
            self.node.get_logger().error(
                f"{key} is {value} on {self.owner} but {self.node.values[key]} here, and read-only: "
                f"restart the {self.node.get_name()} with {key}:={value}"
            )
        self.adopt({k: v for k, v in values.items() if k not in fixed}, "start values")
        self.synced = True

    def _on_event(self, event: ParameterEvent) -> None:
        if event.node != self.owner:
            return
        values = {
            p.name: parameter_value_to_python(p.value)
            for p in (*event.new_parameters, *event.changed_parameters)
            if p.name in self.keys
        }
        differ = self._differ(values)
        if not differ:
            return
        stamp = time_ns(event.stamp)
        if self.node.defers_sets():  # checked off the loop, set at a sample boundary (nodes.livesets)
            self.node.live_sets.submit(_params(differ), lambda: self._set(differ, "a change", stamp))
        else:
            self._set(differ, "a change", stamp)

    def _differ(self, values: Mapping[str, Value | None]) -> dict[str, Value]:
        return {k: v for k, v in values.items() if k in self._settable and v is not None and v != self.node.values[k]}

    def adopt(self, values: Mapping[str, Value | None], what: str, stamp_ns: int | None = None) -> bool:
        """Set the owner's ``values`` on this node (one atomic set, through its checks); True if applied.

        ``stamp_ns`` is the ROS time of the owner's change (its event's stamp), None for start values:
        the node reads it as :attr:`change_stamp_ns` while it applies the values.
        """
        differ = self._differ(values)
        return self._set(differ, what, stamp_ns) if differ else True

    def _set(self, differ: Mapping[str, Value], what: str, stamp_ns: int | None) -> bool:
        self._applying = True
        self.change_stamp_ns = stamp_ns
        try:
            result = self.node.set_parameters_atomically(_params(differ))
        finally:
            self._applying = False
            self.change_stamp_ns = None
        listed = ", ".join(f"{k}={v}" for k, v in differ.items())
        if result.successful:
            self.node.note_later(f"following {self.owner}, {what}: {listed}")
            return True
        self.node.count("owner_values_refused")
        self.node.get_logger().error(f"cannot follow {self.owner}, {what} ({listed}): {result.reason}")
        return False


def _params(values: Mapping[str, Value]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]

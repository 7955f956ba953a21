"""A node's schema parameters: declared with their descriptors, and every set checked as at start-up.

Each node declares exactly its keys (:func:`~dc_servo_friction.core.schema.keys_for_node`), with
ranges, units and descriptions from the schema. A set is validated with the whole new set of values
(cross-field rules, :func:`~dc_servo_friction.nodes.parameters.changed_values`) and by the node's own
check (:meth:`SettableNode.check_spec`) before rclpy accepts it; a refusal carries the reason. While
the node's real-time loop runs, that work runs off the loop and the set is taken at a sample
boundary (nodes.livesets). Log lines of a set wait for such a boundary too (:meth:`SettableNode.note_later`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from dc_servo_friction.core.params import Config
from dc_servo_friction.core.schema import SPECS, ConfigError, Value, keys_for_node
from dc_servo_friction.core.timing import TimingParams
from dc_servo_friction.nodes.livesets import CheckSpec
from dc_servo_friction.nodes.parameters import changed_values, descriptor, start_values

if TYPE_CHECKING:
    from dc_servo_friction.nodes.livesets import LiveSets
    from dc_servo_friction.nodes.owner import OwnerFollow


class SettableNode(Node):
    """A node with the schema parameters of its name (see the module docstring).

    Attributes:
        values: The node's parameter values by key (exactly :func:`keys_for_node` of its name).
        config: The experiment Config of those values (other keys at their defaults: unused).
        timing: The typed ``timing.*`` values, rebuilt after every accepted change.
    """

    #: Where another node owns some of this node's keys: takes its values (set by the subclass: nodes.owner).
    owner_follow: OwnerFollow | None
    #: Sets while the real-time loop runs (set by the subclass: nodes.livesets).
    live_sets: LiveSets

    def __init__(self, name: str) -> None:
        """Declare the node's schema parameters, validated by the core.

        Raises:
            ConfigError: an override (params file or ``-p``) is invalid; the message names it.
        """
        super().__init__(name)
        overrides: Mapping[str, Parameter] = getattr(self, "_parameter_overrides", {})
        self.values = start_values(keys_for_node(name), overrides)
        self.config = Config.from_values(self.values)
        self.timing = TimingParams.from_values(self.values)
        for key, value in self.values.items():
            self.declare_parameter(key, value, descriptor(SPECS[key]), ignore_override=True)
        self._pending: tuple[dict[str, Value], Config, TimingParams | None] | None = None
        #: Log lines waiting for :meth:`flush_notes`.
        self.notes: list[str | Callable[[], str]] = []
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        if self.owner_follow is not None and (why := self.owner_follow.refusal(p.name for p in params)):
            self._pending = None
            return SetParametersResult(successful=False, reason=why)
        checked = self.live_sets.take(params)
        try:
            if checked is None:
                new, config = changed_values(self.values, params, self.config)
                self.check_values(config)
                timing = None
            else:  # computed off the loop (nodes.livesets): the node keeps what its check gave
                done = checked.result()
                new, config, timing = done.values, done.config, done.timing
                self.keep_check(config, done.kept)
        except ConfigError as exc:
            self._pending = None
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:  # a check that fails unexpectedly still answers the caller: refused
            self._pending = None
            reason = f"the check of the new values failed: {type(exc).__name__}: {exc}"
            self.get_logger().error(f"parameter set refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        self._pending = new, config, timing
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        if self._pending is None:
            return
        (new, config, timing), self._pending = self._pending, None
        if new == self.values:
            return
        self.values = new
        self.config = config
        self.timing = TimingParams.from_values(new) if timing is None else timing
        self.apply_config(self.config)
        self.note_later(f"parameters changed: {', '.join(p.name for p in params)}")

    def note_later(self, line: str | Callable[[], str]) -> None:
        """Log ``line`` (INFO; a callable: the line it returns, made then) off the sample path: at :meth:`flush_notes`.

        A log call costs about half a millisecond of Python here; a parameter set must not spend
        it before the next sample is answered.
        """
        self.notes.append(line)

    def flush_notes(self, most: int | None = None) -> None:
        """Log the lines of :meth:`note_later`, the oldest ``most`` (all if None), where a delay costs nothing."""
        notes, self.notes = self.notes[:most], self.notes[len(self.notes) if most is None else most :]
        for line in notes:
            self.get_logger().info(line if isinstance(line, str) else line())

    def at_slot(self) -> None:
        """A sample boundary with a period of slack: one piece of deferred work, the oldest kind first.

        A log line of :meth:`note_later`, else a step of a live set (nodes.livesets), else :meth:`read_ahead`.
        """
        if self.notes:
            self.flush_notes(1)
        elif self.live_sets.queue:
            self.live_sets.slot()
        else:
            self.read_ahead()

    def read_ahead(self) -> None:
        """At a slot with nothing else to do: read what a change prepared off the loop sent back (node-specific)."""

    def defers_sets(self) -> bool:
        """Whether a set waits for a sample boundary of the node's loop (its real-time loop runs: nodes.livesets)."""
        return False

    def check_spec(self) -> CheckSpec:
        """The node's check of a new Config: a module-level function and its other arguments, or (None, ()).

        The function gets the Config and then those arguments, raises ConfigError to refuse, and
        returns what :meth:`keep_check` keeps. It runs in the set callback or off the loop
        (nodes.livesets), so it uses nothing but its arguments.
        """
        return None, ()

    def check_values(self, config: Config) -> None:
        """Check the Config of a whole new set of values in the callback (:meth:`check_spec`; raise ConfigError)."""
        check, state = self.check_spec()
        self.keep_check(config, None if check is None else check(config, *state))

    def keep_check(self, config: Config, kept: Any) -> None:
        """Keep what the check of ``config`` returned, for :meth:`apply_config` (the set was accepted)."""

    def apply_config(self, config: Config) -> None:
        """Rebuild the node's core objects after a validated runtime change (``self.timing`` is new already)."""

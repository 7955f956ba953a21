"""The parameter declaration (:class:`ParamSpec`) and the check of one value against it.

Part of :mod:`dc_servo_friction.core.schema`; import the names from there.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

Value = bool | int | float | str | list[float]


class ConfigError(ValueError):
    """A configuration value, key or file is invalid; the message names it and the allowed range."""


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one parameter.

    Attributes:
        key: Dotted name, e.g. ``drive.R_A``.
        default: Default value; its Python type is the parameter's type.
        unit: Physical unit ("" for dimensionless or text).
        description: What the parameter means (paper equation where relevant).
        low: Lower bound or None.
        high: Upper bound or None.
        low_open: True if the lower bound is excluded (``value > low``).
        choices: Allowed values of a text parameter.
        read_only: True where a change mid-run makes no sense (structure, rate, mode).
        required: True if the default (an empty text) must be overridden before a node starts.
    """

    key: str
    default: Value
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False
    required: bool = False

    @property
    def kind(self) -> type:
        """Python type of the value (bool, int, float, str or list)."""
        return type(self.default)

    def range_text(self) -> str:
        """Human-readable allowed range, used in every error message."""
        if self.required:
            return "a non-empty text (required)"
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.kind is bool:
            return "true or false"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "(" if (self.low is None or self.low_open) else "["
        right = ")" if self.high is None else "]"
        what = "finite numbers" if self.kind is not list else "lists of finite numbers"
        return f"{what} in {left}{lo}, {hi}{right}" + (f" {self.unit}" if self.unit else "")


def nearest(name: str, known: Iterable[str]) -> str:
    """Return ' (did you mean X?)' for the nearest of ``known`` to ``name``, or ''."""
    match = difflib.get_close_matches(name, list(known), n=1, cutoff=0.5)
    return f" (did you mean {match[0]}?)" if match else ""


def _to_float(spec: ParamSpec, value: float) -> float:
    """float(value), with an integer too large for a float refused as out of range."""
    try:
        return float(value)
    except OverflowError:
        msg = f"{spec.key} = {value!r} is out of range: expected {spec.range_text()}"
        raise ConfigError(msg) from None


def _check_number(spec: ParamSpec, value: float) -> None:
    if not math.isfinite(value):
        msg = f"{spec.key} = {value!r} is not allowed: expected {spec.range_text()}"
        raise ConfigError(msg)
    below = spec.low is not None and (value <= spec.low if spec.low_open else value < spec.low)
    above = spec.high is not None and value > spec.high
    if below or above:
        msg = f"{spec.key} = {value!r} is out of range: expected {spec.range_text()}"
        raise ConfigError(msg)


def check_value(spec: ParamSpec, value: Any) -> Value:
    """Check one value against ``spec`` and return it in the parameter's type.

    Strings are parsed (``"2.5"``, ``"false"``, ``"[1, 2]"``) so CLI text and YAML values share
    this path. Raises ConfigError naming the key, the value and the allowed range.
    """
    key = spec.key
    kind = spec.kind
    original = value

    def bad() -> ConfigError:
        # Built only on an error: the message's text costs more than the check of a good value.
        return ConfigError(f"{key} = {original!r} has the wrong type: expected {spec.range_text()}")

    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.strip().lower() in ("true", "1", "yes")
        raise bad()
    if kind is str:
        if not isinstance(value, str) or (spec.choices and value not in spec.choices):
            msg = f"{key} = {value!r} is not allowed: expected {spec.range_text()}{nearest(str(value), spec.choices)}"
            raise ConfigError(msg)
        return value
    if kind is list:
        if isinstance(value, str):
            text = value.strip().strip("[]")
            try:
                value = [float(part) for part in text.split(",") if part.strip()]
            except ValueError:
                raise bad() from None
        if not isinstance(value, (list, tuple)) or not value or isinstance(value, str):
            raise bad()
        out: list[float] = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise bad()
            item_value = _to_float(spec, item)
            _check_number(spec, item_value)
            out.append(item_value)
        return out
    # int or float
    number: float
    if isinstance(value, bool):
        raise bad()
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            raise bad() from None
    elif isinstance(value, (int, float)):
        number = _to_float(spec, value)
    else:
        raise bad()
    _check_number(spec, number)
    if kind is int:
        if number != int(number):
            raise bad()
        return int(number)
    return number

"""The diagnostics statuses of a recorded run, as numbers (no rclpy)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dc_servo_friction.bag.run_data import RunData


@dataclass(frozen=True)
class KeyStats:
    """Summary of one numeric diagnostics key of one node.

    Attributes:
        last: Last published value.
        minimum: Smallest value.
        maximum: Largest value.
        count: Number of messages carrying the key.
    """

    last: float
    minimum: float
    maximum: float
    count: int


def number(text: str) -> float | None:
    """The finite number a diagnostics value starts with, else None."""
    try:
        value = float(text.strip().split()[0]) if text.strip() else None
    except (ValueError, IndexError):
        return None
    return value if value is not None and math.isfinite(value) else None


def diagnostics_summary(run: RunData) -> dict[str, dict[str, KeyStats]]:
    """Summarise every numeric key/value pair of every node's diagnostics status."""
    series: dict[str, dict[str, list[float]]] = {}
    for d in run.diagnostics:
        for key, text in d.values.items():
            value = number(text)
            if value is not None:
                series.setdefault(d.name, {}).setdefault(key, []).append(value)
    return {
        node: {key: KeyStats(vals[-1], min(vals), max(vals), len(vals)) for key, vals in keys.items()}
        for node, keys in series.items()
    }


def drive_values(run: RunData, key: str) -> list[float]:
    """Every value of diagnostics key ``key`` in the drive's statuses."""
    values = (number(d.values.get(key, "")) for d in run.diagnostics if d.name.rsplit("/", 1)[-1] == "drive")
    return [v for v in values if v is not None]


def drive_median(run: RunData, key: str) -> float:
    """The median of diagnostics key ``key`` over the drive's statuses (NaN without)."""
    values = drive_values(run, key)
    return float(np.median(values)) if values else math.nan


def node_medians(run: RunData, key: str) -> dict[str, float]:
    """Per node (status name), the median of diagnostics key ``key`` over its statuses (nodes without it left out)."""
    series: dict[str, list[float]] = {}
    for d in run.diagnostics:
        value = number(d.values.get(key, ""))
        if value is not None:
            series.setdefault(d.name, []).append(value)
    return {node: float(np.median(values)) for node, values in sorted(series.items())}

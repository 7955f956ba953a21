"""The diagnostics statuses of a recorded run, as numbers (no rclpy)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dc_servo_friction.bag.run_data import RunData
from dc_servo_friction.contract import PROCESS_NODES_KEY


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


def process_nodes(run: RunData) -> dict[str, str]:
    """Per node (status name) hosted with others, the nodes of its process (its last ``process_nodes`` value)."""
    out: dict[str, str] = {}
    for d in run.diagnostics:
        nodes = d.values.get(PROCESS_NODES_KEY)
        if nodes:
            out[d.name] = nodes
    return dict(sorted(out.items()))


def cpu_by_process(cpu: dict[str, float], shared: dict[str, str]) -> list[tuple[str, float]]:
    """(label, CPU per sample [us]) once per process: a composed process's nodes joined by ``+``, one figure.

    ``cpu`` is :func:`node_medians` of ``cpu_us_per_sample`` (every hosted node reports its process's CPU),
    ``shared`` is :func:`process_nodes`; the figure of a composed process is the median over its nodes.
    """
    groups: dict[str, list[float]] = {}
    for node, us in cpu.items():
        label = "+".join(shared[node].split()) if node in shared else node.lstrip("/")
        groups.setdefault(label, []).append(us)
    return [(label, float(np.median(values))) for label, values in groups.items()]

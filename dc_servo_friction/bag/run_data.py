"""A bag read back and aligned by sample stamp: :class:`RunData`, what the analysis works on (no rclpy).

Built by :func:`dc_servo_friction.bag.align.read_bag`.
"""

from __future__ import annotations

import contextlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.records import DiagnosticSample, TopicSummary

if TYPE_CHECKING:
    from dc_servo_friction.core.params import Config


@dataclass
class RunData:
    """A bag read back: aligned signals and the context of the run.

    Attributes:
        path: The bag (directory, or the storage file for a bare file).
        storage: ``mcap`` or ``sqlite3``.
        stamp_ns: Stamps of the drive/state samples [ns], strictly increasing (int64).
        signals: Arrays aligned to ``stamp_ns``, names and units as in core.engine.SIGNALS
            (``t`` [s] from the stamp of sample 0); NaN where a topic had no message for a stamp.
        custom_data: The bag's custom_data (or the sidecar copy when the metadata is lost).
        topics: Every topic of the bag.
        counts: Messages per contract topic name (``drive/state``, ...).
        diagnostics: Every diagnostics status, in stamp order.
        clock_ns: Stamps of ``clock`` messages [ns].
        receive_ns: Per contract JointState topic, the bag's log time (when the recorder received
            the message) [ns], aligned to ``stamp_ns``; -1 where the topic had no message.
        namespace: Namespace of the contract topics ("" for none).
        truncated: True if the recording did not finish (metadata or file end missing).
        warnings: One-line notes (truncation, duplicate or unmatched stamps, ...).
    """

    path: Path
    storage: str
    stamp_ns: np.ndarray
    signals: dict[str, np.ndarray]
    custom_data: dict[str, str]
    topics: dict[str, TopicSummary]
    counts: dict[str, int]
    diagnostics: list[DiagnosticSample]
    clock_ns: np.ndarray
    receive_ns: dict[str, np.ndarray] = field(default_factory=dict)
    namespace: str = ""
    truncated: bool = False
    warnings: list[str] = field(default_factory=list)

    def config(self) -> Config | None:
        """The run's configuration from custom_data, or None if the bag has none.

        Raises:
            BagError: custom_data holds an invalid configuration.
        """
        text = self.custom_data.get("config")
        if text is None:
            return None
        from dc_servo_friction.core.params import Config
        from dc_servo_friction.core.schema import ConfigError

        try:
            values = json.loads(text)
            return Config.from_values(values)
        except (ValueError, ConfigError, TypeError) as exc:
            msg = f"{self.path}: custom_data 'config' is invalid: {exc}"
            raise BagError(msg) from None

    def custom_json(self, key: str) -> Any:
        """Parse a JSON custom_data value (None if absent or not JSON)."""
        text = self.custom_data.get(key)
        if text is None:
            return None
        try:
            return json.loads(text)
        except ValueError:
            return None

    @property
    def timing_mode(self) -> str:
        """``offline``, ``lockstep``, ``realtime`` or ``unknown``."""
        return self.custom_data.get("timing_mode", "unknown")

    @property
    def period_s(self) -> float:
        """Sample period [s]: from custom_data, else the median stamp difference (NaN if unknown)."""
        text = self.custom_data.get("period_ns")
        if text is not None:
            with contextlib.suppress(ValueError):
                return float(text) * 1.0e-9
        if self.stamp_ns.size > 1:
            return float(np.median(np.diff(self.stamp_ns))) * 1.0e-9
        return math.nan

    def select(self, keep: np.ndarray) -> RunData:
        """A copy restricted to the samples where the boolean mask ``keep`` is True."""
        keep = np.asarray(keep, dtype=bool)
        return RunData(
            path=self.path,
            storage=self.storage,
            stamp_ns=self.stamp_ns[keep],
            signals={k: v[keep] for k, v in self.signals.items()},
            custom_data=dict(self.custom_data),
            topics=dict(self.topics),
            counts=dict(self.counts),
            diagnostics=list(self.diagnostics),
            clock_ns=self.clock_ns.copy(),
            receive_ns={k: v[keep] for k, v in self.receive_ns.items()},
            namespace=self.namespace,
            truncated=self.truncated,
            warnings=list(self.warnings),
        )

    def has(self, topic: str) -> bool:
        """True if the contract topic (``drive/command``, ...) has at least one message."""
        return self.counts.get(topic, 0) > 0

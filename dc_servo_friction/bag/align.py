"""Aligning a bag's topics by header stamp into arrays: raw messages to :class:`RunData` (no rclpy).

The ``drive/state`` stamps are the sample grid; every other JointState topic is placed on the sample
whose stamp it carries (NaN where it has none), so signals of one sample line up whatever the
receive order was. Signal names are those of :data:`dc_servo_friction.core.engine.SIGNALS`.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from dc_servo_friction.bag.codec import (
    JOINT_FIELDS,
    JointStateCodec,
    decode_clock,
    decode_diagnostics,
    leading_stamp_ns,
)
from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.reader import read_raw, resolve_bag
from dc_servo_friction.bag.records import RawBag, TopicSummary
from dc_servo_friction.bag.run_data import RunData
from dc_servo_friction.contract import ABSOLUTE_TOPICS, EPOCH_TOPIC, JOINT_TOPICS, TOPIC_BY_NAME

#: Aligned signal -> (contract topic, JointState field). Names as in core.engine.SIGNALS.
SIGNAL_SOURCES: dict[str, tuple[str, str]] = {
    "reference": ("reference", "position"),
    "reference_velocity": ("reference", "velocity"),
    "theta": ("drive/state", "position"),
    "omega": ("drive/state", "velocity"),
    "current": ("drive/state", "effort"),
    "voltage": ("drive/command", "effort"),
    "u_comp": ("controller/compensation", "effort"),
    "error": ("controller/compensation", "position"),
    "model_theta": ("model/state", "position"),
    "model_omega": ("model/state", "velocity"),
    "model_current": ("model/state", "effort"),
    "model_voltage": ("model/command", "effort"),
    "friction_torque": ("drive/friction", "effort"),
}


def read_bag(
    path: str | Path,
    *,
    namespace: str | None = None,
    allow_truncated: bool = False,
    require: Sequence[str] = ("drive/state",),
    progress: Callable[[float], None] | None = None,
) -> RunData:
    """Read a bag written by the recorder or by :func:`~dc_servo_friction.bag.writer.write_result_bag`.

    Args:
        path: Bag, run directory or storage file (:func:`~dc_servo_friction.bag.reader.resolve_bag`).
        namespace: Namespace of the contract topics (default: the only one present).
        allow_truncated: Return what a recording that did not finish holds (``truncated=True``)
            instead of raising.
        require: Contract topics that must have messages.
        progress: Called with the fraction of messages decoded (0..1).

    Raises:
        BagError: Missing path, not a bag, a truncated bag (unless allowed), missing topics,
            corrupt messages. The message is one line.
    """
    bag = resolve_bag(path)
    raw = read_raw(bag)
    if raw.truncated and not allow_truncated:
        total = sum(len(v) for v in raw.messages.values())
        msg = f"{bag}: truncated bag ({raw.note}); --allow-truncated reads the {total} messages before the cut"
        raise BagError(msg)
    return _assemble(bag, raw, namespace, require, progress)


def _namespaces(topics: Mapping[str, TopicSummary]) -> list[str]:
    suffix = "/drive/state"
    return sorted({name[: -len(suffix)] for name in topics if name.endswith(suffix)})


def _assemble(
    bag: Path,
    raw: RawBag,
    namespace: str | None,
    require: Sequence[str],
    progress: Callable[[float], None] | None,
) -> RunData:
    found = _namespaces(raw.topics)
    if namespace is None:
        if len(found) > 1:
            msg = f"{bag}: contract topics under several namespaces ({', '.join(n or '/' for n in found)}); choose one"
            raise BagError(msg)
        ns = found[0] if found else ""
    else:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    by_contract: dict[str, str] = {}
    for name in TOPIC_BY_NAME:
        full = f"{ns}/{name}"
        if full in raw.topics:
            by_contract[name] = full
        elif name in ABSOLUTE_TOPICS and f"/{name}" in raw.topics:
            by_contract[name] = f"/{name}"
    counts = {name: len(raw.messages.get(full, [])) for name, full in by_contract.items()}
    missing = [name for name in require if counts.get(name, 0) == 0]
    if missing:
        have = ", ".join(sorted(raw.topics)) or "no topics"
        what = "truncated bag without" if raw.truncated else "bag without"
        msg = f"{bag}: {what} messages on {', '.join(f'{ns}/{m}' for m in missing)} (it has: {have})"
        raise BagError(msg)
    warnings: list[str] = []
    if raw.truncated:
        warnings.append(f"truncated bag: {raw.note}")
    codec = JointStateCodec()
    total = sum(counts.get(t, 0) for t in JOINT_TOPICS) or 1
    done = 0
    decoded: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for topic in JOINT_TOPICS:
        full = by_contract.get(topic, "")
        msgs = raw.messages.get(full, [])
        stamps = np.empty(len(msgs), dtype=np.int64)
        values = np.empty((len(msgs), 3), dtype=float)
        logs = np.fromiter((log for log, _ in msgs), dtype=np.int64, count=len(msgs))
        for j, (_, data) in enumerate(msgs):
            try:
                s, p, v, e = codec.decode(data)
            except BagError as exc:
                msg = f"{bag}: {full} message {j}: {exc}"
                raise BagError(msg) from None
            stamps[j] = s
            values[j] = (p, v, e)
            done += 1
            if progress is not None and done % 20000 == 0:
                progress(done / total)
        decoded[topic] = (stamps, values, logs)
    if progress is not None:
        progress(1.0)
    base_raw = decoded["drive/state"][0] if "drive/state" in decoded else np.empty(0, dtype=np.int64)
    base = np.unique(base_raw)
    if base.size != base_raw.size:
        warnings.append(
            f"drive/state: {base_raw.size - base.size} duplicate stamps (the last message of a stamp is used)"
        )
    epochs = raw.messages.get(by_contract.get(EPOCH_TOPIC, ""), [])
    origin = _origin(raw.custom, base, [leading_stamp_ns(d, 0) for _, d in epochs])
    signals: dict[str, np.ndarray] = {"t": (base - origin).astype(np.float64) / 1.0e9}
    receive: dict[str, np.ndarray] = {}
    for topic, (stamps, values, logs) in decoded.items():
        if topic not in by_contract:
            continue
        idx = np.searchsorted(base, stamps)
        ok = idx < base.size
        ok[ok] = base[idx[ok]] == stamps[ok]
        # The model runs a few samples ahead of the drive: stamps after the last drive sample are expected.
        stray = int(((~ok) & (stamps <= (base[-1] if base.size else -1))).sum())
        if topic != "drive/state" and stray:
            warnings.append(f"{topic}: {stray} messages with stamps that match no drive/state sample")
        rec = np.full(base.size, -1, dtype=np.int64)
        rec[idx[ok]] = logs[ok]
        receive[topic] = rec
        for name, (src, fld) in SIGNAL_SOURCES.items():
            if src != topic:
                continue
            out = np.full(base.size, math.nan)
            out[idx[ok]] = values[ok, JOINT_FIELDS.index(fld)]
            signals[name] = out
    diagnostics = decode_diagnostics(bag, raw.messages.get(by_contract.get("diagnostics", ""), []))
    clock_msgs = raw.messages.get(by_contract.get("clock", ""), [])
    clock = np.array([decode_clock(d) for _, d in clock_msgs], dtype=np.int64)
    return RunData(
        path=bag,
        storage=raw.storage,
        stamp_ns=base,
        signals=signals,
        custom_data=dict(raw.custom),
        topics=raw.topics,
        counts={name: counts.get(name, 0) for name in TOPIC_BY_NAME},
        diagnostics=diagnostics,
        clock_ns=clock,
        receive_ns=receive,
        namespace=ns,
        truncated=raw.truncated,
        warnings=warnings,
    )


def _origin(custom: Mapping[str, str], base: np.ndarray, epochs: Sequence[int]) -> int:
    """Stamp of sample 0 [ns]: the drive's first epoch (contract), else custom_data's, else the first stamp."""
    if epochs:
        return int(epochs[0])
    text = custom.get("stamp_origin_ns")
    if text is not None:
        with contextlib.suppress(ValueError):
            return int(text)
    return int(base[0]) if base.size else 0

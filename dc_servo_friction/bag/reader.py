"""Where a bag is, and its messages as stored: the storage-independent reader (no rclpy).

:func:`resolve_bags` is the one place that maps what a user names to bags: a bag directory, its
``.mcap`` / ``.db3`` file or ``metadata.yaml``, the run directory of `dc-servo run --out DIR`
(bag in ``DIR/bag/``), or a directory of bags such as `dc-servo simulate --out DIR` writes (one
bag directory per run). :func:`read_raw` reads a bag with rosbags when its metadata is intact and
falls back to the storage scanners (:mod:`.storage_mcap`, :mod:`.storage_sqlite3`) for a recording
that did not finish.
"""

from __future__ import annotations

import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dc_servo_friction.bag.errors import BagError, os_text
from dc_servo_friction.bag.metadata import load_sidecar, metadata_custom_data
from dc_servo_friction.bag.records import RawBag, TopicSummary, qos_dicts
from dc_servo_friction.bag.storage_mcap import scan_mcap_file
from dc_servo_friction.bag.storage_sqlite3 import read_sqlite_file

#: Suffixes of the storage files of a bag, by storage plugin.
STORAGE_SUFFIXES: dict[str, str] = {"mcap": ".mcap", "sqlite3": ".db3"}
#: The bag directory inside the run directory of `dc-servo run --out DIR`.
RUN_BAG_DIR = "bag"
_GLOB_CHARS = frozenset("*?[")


def _is_bag_dir(path: Path) -> bool:
    """True for a bag directory: its metadata, or the storage file of a recording that did not finish."""
    if not path.is_dir():
        return False
    return (path / "metadata.yaml").is_file() or any(
        f.is_file() for suffix in STORAGE_SUFFIXES.values() for f in path.glob("*" + suffix)
    )


def _run_or_bag(path: Path) -> Path | None:
    """The bag of a bag directory or of a run directory (``DIR/bag``), None if neither."""
    if _is_bag_dir(path):
        return path
    if _is_bag_dir(path / RUN_BAG_DIR):
        return path / RUN_BAG_DIR
    return None


def resolve_bags(path: str | Path) -> list[Path]:
    """Every bag a path names, in name order.

    Looked for, in this order: a storage file itself (``.mcap``, ``.db3``; ``metadata.yaml`` names its
    directory); a bag directory (``metadata.yaml`` or a storage file in it); a run directory
    (``DIR/bag/``, as `dc-servo run --out DIR` writes); a directory whose subdirectories are bags or
    run directories (as `dc-servo simulate --out DIR` writes).

    Raises:
        BagError: The path is missing or names no bag; the one-line message lists what was looked for.
    """
    p = Path(path)
    if not p.exists():
        pattern = bool(_GLOB_CHARS & set(str(p)))
        hint = " (a pattern the shell matched to nothing: name the run or bag directory)" if pattern else ""
        msg = f"{p}: no such file or directory{hint}"
        raise BagError(msg)
    if p.is_file():
        if p.name == "metadata.yaml":
            return [p.parent]
        if p.suffix in STORAGE_SUFFIXES.values():
            return [p]
        msg = f"{p}: not a bag (expected a bag or run directory, or a .mcap or .db3 file)"
        raise BagError(msg)
    if not p.is_dir():
        msg = f"{p}: not a bag (not a file or directory)"
        raise BagError(msg)
    own = _run_or_bag(p)
    if own is not None:
        return [own]
    found = [b for b in (_run_or_bag(d) for d in sorted(p.iterdir())) if b is not None]
    if found:
        return found
    msg = (
        f"{p}: not a bag: looked for metadata.yaml, *.mcap or *.db3 in it, in {p / RUN_BAG_DIR}/ "
        f"(a `dc-servo run --out` directory) and in its subdirectories (a `dc-servo simulate --out` directory)"
    )
    raise BagError(msg)


def resolve_bag(path: str | Path) -> Path:
    """The one bag a path names (see :func:`resolve_bags` for what is looked for).

    Raises:
        BagError: No bag, or several (the message names them).
    """
    bags = resolve_bags(path)
    if len(bags) > 1:
        names = ", ".join(b.name if b.parent == Path(path) else str(b) for b in bags)
        msg = f"{path}: holds {len(bags)} bags ({names}): name one of them"
        raise BagError(msg)
    return bags[0]


def read_raw(bag: Path) -> RawBag:
    """Read every message of a resolved bag (:func:`resolve_bag`): a bag directory or a storage file.

    Raises:
        BagError: Not a bag, unreadable storage, several storage files without usable metadata.
    """
    if bag.is_file():
        custom = metadata_custom_data(bag.parent) or load_sidecar(bag.parent)
        if bag.suffix == STORAGE_SUFFIXES["mcap"]:
            return scan_mcap_file(bag, custom)
        if bag.suffix == STORAGE_SUFFIXES["sqlite3"]:
            return read_sqlite_file(bag, custom, truncated=False)
        msg = f"{bag}: not a bag (expected a bag directory, a .mcap or a .db3 file)"
        raise BagError(msg)
    files = [f for suffix in STORAGE_SUFFIXES.values() for f in sorted(bag.glob("*" + suffix))]
    if (bag / "metadata.yaml").is_file():
        try:
            return _read_with_rosbags(bag)
        except BagError as exc:
            if not files:
                raise
            return _recover(bag, files, note=str(exc).split(": ", 1)[-1])
    if not files:
        msg = f"{bag}: not a bag (no metadata.yaml and no .mcap or .db3 file)"
        raise BagError(msg)
    return _recover(bag, files, note="metadata.yaml is missing: the recording did not finish")


def _recover(bag: Path, files: list[Path], note: str) -> RawBag:
    sidecar = load_sidecar(bag)
    if len(files) > 1:
        msg = f"{bag}: {len(files)} storage files and no usable metadata; cannot tell their order"
        raise BagError(msg)
    file = files[0]
    raw = scan_mcap_file(file, sidecar) if file.suffix == ".mcap" else read_sqlite_file(file, sidecar, truncated=True)
    raw.truncated = True
    raw.note = note if not raw.note else f"{note}; {raw.note}"
    return raw


def _read_with_rosbags(bag: Path) -> RawBag:
    from rosbags.interfaces import ConnectionExtRosbag2
    from rosbags.rosbag2 import Reader, ReaderError

    messages: dict[str, list[tuple[int, bytes]]] = {}
    topics: dict[str, TopicSummary] = {}
    storage = "sqlite3" if any(bag.glob("*.db3")) else "mcap"
    try:
        with Reader(bag) as reader:
            custom = metadata_custom_data(bag)
            types: dict[str, str] = {}
            qos: dict[str, list[dict[str, Any]]] = {}
            for conn in reader.connections:
                types[conn.topic] = conn.msgtype
                messages.setdefault(conn.topic, [])
                if isinstance(conn.ext, ConnectionExtRosbag2):
                    qos[conn.topic] = qos_dicts(conn.ext.offered_qos_profiles)
            for conn, stamp, data in reader.messages():
                messages[conn.topic].append((stamp, bytes(data)))
    except ReaderError as exc:
        msg = f"{bag}: unreadable bag: {exc}"
        raise BagError(msg) from None
    except (OSError, sqlite3.Error, struct.error, EOFError, ValueError, KeyError) as exc:
        msg = f"{bag}: unreadable bag: {os_text(exc)}"
        raise BagError(msg) from None
    for name, msgs in messages.items():
        topics[name] = TopicSummary(name, types[name], len(msgs), qos.get(name, []))
    if not custom:
        custom = load_sidecar(bag)
    return RawBag(topics, messages, custom, storage, truncated=False)


@dataclass(frozen=True)
class RawMessages:
    """Every message of a bag, undecoded, in log-time order (what `dc-servo play` republishes).

    Attributes:
        topics: Topic name -> summary (type, count, offered QoS).
        messages: ``(log_time_ns, topic, cdr_bytes)`` sorted by log time (stable: the recorded order
            of messages with equal log times is kept).
        custom_data: The bag's custom_data.
        truncated: True if the recording did not finish.
    """

    topics: dict[str, TopicSummary]
    messages: list[tuple[int, str, bytes]]
    custom_data: dict[str, str]
    truncated: bool


def read_messages(path: str | Path, *, allow_truncated: bool = False) -> RawMessages:
    """Read every message of a bag without decoding it.

    Args:
        path: Bag, run directory or storage file (:func:`resolve_bag`).
        allow_truncated: Return what a recording that did not finish holds instead of raising.

    Raises:
        BagError: Missing path, not a bag, a truncated bag (unless allowed).
    """
    bag = resolve_bag(path)
    raw = read_raw(bag)
    if raw.truncated and not allow_truncated:
        msg = f"{bag}: truncated bag ({raw.note}); --allow-truncated reads the messages before the cut"
        raise BagError(msg)
    merged = [(log, topic, data) for topic, msgs in raw.messages.items() for log, data in msgs]
    order = sorted(range(len(merged)), key=lambda j: merged[j][0])
    return RawMessages(raw.topics, [merged[j] for j in order], dict(raw.custom), raw.truncated)

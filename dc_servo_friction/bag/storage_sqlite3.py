"""sqlite3 storage: a rosbag2 ``.db3`` read with plain sqlite3, read-only (no rclpy).

Works without ``metadata.yaml`` (a recording that did not finish): the topics and messages tables
hold everything.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Mapping
from pathlib import Path

from dc_servo_friction.bag.errors import BagError
from dc_servo_friction.bag.records import RawBag, TopicSummary, parse_qos_text


def read_sqlite_file(file: Path, sidecar: Mapping[str, str], truncated: bool) -> RawBag:
    """Read a rosbag2 .db3 with plain sqlite3 (read-only; works without metadata.yaml)."""
    try:
        conn = sqlite3.connect(f"file:{file}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        msg = f"{file}: cannot open sqlite3 storage: {exc}"
        raise BagError(msg) from None
    try:
        rows = conn.execute("SELECT id, name, type, offered_qos_profiles FROM topics").fetchall()
        names = {int(r[0]): (str(r[1]), str(r[2]), str(r[3] or "")) for r in rows}
        messages: dict[str, list[tuple[int, bytes]]] = {name: [] for name, _, _ in names.values()}
        for tid, stamp, blob in conn.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id"):
            if tid in names:
                messages[names[tid][0]].append((int(stamp), bytes(blob)))
    except sqlite3.Error as exc:
        msg = f"{file}: not a rosbag2 sqlite3 storage: {exc}"
        raise BagError(msg) from None
    finally:
        conn.close()
    topics = {
        name: TopicSummary(name, msgtype, len(messages[name]), parse_qos_text(qos_text))
        for name, msgtype, qos_text in names.values()
    }
    return RawBag(topics, messages, dict(sidecar), "sqlite3", truncated=truncated)

"""MCAP storage: a record-by-record scan that also reads files cut anywhere (no rclpy).

A recording killed before it closed has no MCAP summary or footer; rosbags' reader refuses such a
file, this scanner returns every complete record before the cut.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from dc_servo_friction.bag.errors import BagError, os_text
from dc_servo_friction.bag.records import RawBag, TopicSummary, parse_qos_text

#: First bytes of every MCAP file.
MAGIC = b"\x89MCAP0\r\n"


def _mcap_string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise struct.error("string exceeds its record")
    return bytes(buf[pos + 4 : end]).decode("utf-8"), end


def scan_mcap_file(file: Path, sidecar: Mapping[str, str]) -> RawBag:
    """Read an MCAP file record by record, without its summary: works on files cut anywhere.

    Only uncompressed or zstd/lz4 chunks (as rosbags writes them) are supported. Stops at the first
    incomplete record; everything before it is returned.
    """
    try:
        data = file.read_bytes()
    except OSError as exc:
        msg = f"{file}: cannot read: {os_text(exc)}"
        raise BagError(msg) from None
    if not data.startswith(MAGIC):
        msg = f"{file}: not an MCAP file (bad magic)"
        raise BagError(msg)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, list[dict[str, Any]]]] = {}
    messages: dict[str, list[tuple[int, bytes]]] = {}
    note = ""
    complete = False

    def records(buf: memoryview, top: bool) -> Iterator[tuple[int, memoryview]]:
        nonlocal note
        pos = 8 if top else 0
        size = len(buf)
        while pos < size:
            if size - pos < 9:
                note = f"file ends inside a record header at byte {pos} of {size}" if top else "chunk is incomplete"
                return
            op = buf[pos]
            (length,) = struct.unpack_from("<Q", buf, pos + 1)
            end = pos + 9 + length
            if end > size:
                note = f"last record (op 0x{op:02x}) is cut at byte {size} of {end}"
                return
            yield op, buf[pos + 9 : end]
            pos = end

    def handle(op: int, rec: memoryview) -> None:
        if op == 0x03:  # schema
            (sid,) = struct.unpack_from("<H", rec, 0)
            name, _ = _mcap_string(rec, 2)
            schemas[sid] = name
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from("<HH", rec, 0)
            topic, pos = _mcap_string(rec, 4)
            _, pos = _mcap_string(rec, pos)  # message encoding
            qos = _channel_qos(rec, pos)
            channels[cid] = (topic, schemas.get(sid, ""), qos)
            messages.setdefault(topic, [])
        elif op == 0x05:  # message
            (cid,) = struct.unpack_from("<H", rec, 0)
            (log_time,) = struct.unpack_from("<Q", rec, 6)
            if cid in channels:
                messages[channels[cid][0]].append((log_time, bytes(rec[22:])))

    try:
        view = memoryview(data)
        for op, rec in records(view, top=True):
            if op == 0x06:  # chunk
                _, _, usize, _ = struct.unpack_from("<QQQI", rec, 0)
                compression, pos = _mcap_string(rec, 28)
                (csize,) = struct.unpack_from("<Q", rec, pos)
                payload = bytes(rec[pos + 8 : pos + 8 + csize])
                if compression:
                    from rosbags.rosbag2.storage_mcap import decompress

                    payload = decompress(payload, compression, usize, 0)
                for inner_op, inner in records(memoryview(payload), top=False):
                    handle(inner_op, inner)
            elif op == 0x02:  # footer
                complete = True
                break
            else:
                handle(op, rec)
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        note = f"corrupt record ({exc})"
    topics = {
        topic: TopicSummary(topic, msgtype, len(messages[topic]), qos) for topic, msgtype, qos in channels.values()
    }
    raw = RawBag(topics, messages, dict(sidecar), "mcap", truncated=not complete, note=note if not complete else "")
    if not complete and not note:
        raw.note = "MCAP footer missing"
    return raw


def _channel_qos(rec: memoryview, pos: int) -> list[dict[str, Any]]:
    """Parse the ``offered_qos_profiles`` entry of an MCAP channel's metadata map."""
    try:
        (n,) = struct.unpack_from("<I", rec, pos)
        pos += 4
        end = pos + n
        while pos < end:
            key, pos = _mcap_string(rec, pos)
            value, pos = _mcap_string(rec, pos)
            if key == "offered_qos_profiles" and value:
                return parse_qos_text(value)
    except (struct.error, UnicodeDecodeError):  # QoS is informational; a bad entry must not hide the data
        return []
    return []

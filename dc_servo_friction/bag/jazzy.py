"""rosbags' rosbag2 writer made to write what a Jazzy ``ros2 bag record`` writes (no rclpy).

rosbags writes ``ros_distro: rosbags`` into the bag's metadata and an MCAP message's
``publish_time`` equal to its ``log_time``. A Jazzy recorder writes its distribution, and the
sender's time as the publish time. :class:`JazzyWriter` does the same:

* ``ros_distro`` is :data:`ROS_DISTRO`, in ``metadata.yaml`` and in the metadata that the storage
  file holds (the MCAP ``rosbag2`` metadata record, the sqlite3 ``metadata`` table);
* the MCAP ``publish_time`` of a message is the stamp its sender gave it
  (:func:`~dc_servo_friction.bag.codec.leading_stamp_ns`): every message type of the contract begins
  with a ``builtin_interfaces/Time`` (a ``std_msgs/Header``, a ``rosgraph_msgs/Clock`` or the time
  itself), so the stamp is read from the serialized bytes without decoding them. The sqlite3 storage
  has no publish time (its ``messages`` table keeps one timestamp).
"""

from __future__ import annotations

import re
from io import BytesIO
from typing import TYPE_CHECKING

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter, write_record, write_uint16, write_uint32, write_uint64
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from dc_servo_friction.bag.codec import leading_stamp_ns

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

#: The ROS 2 distribution the bags are written for.
ROS_DISTRO = "jazzy"

_DISTRO_LINE = re.compile(r"^(\s*ros_distro:\s*)\S+\s*$", re.MULTILINE)
#: MCAP flushes a chunk once it holds this many bytes (as rosbags' own writer does).
_CHUNK_BYTES = 2**20


def jazzy_metadata(text: str) -> str:
    """``text`` (rosbag2 metadata YAML) with its ``ros_distro`` set to :data:`ROS_DISTRO`."""
    return _DISTRO_LINE.sub(lambda m: m.group(1) + ROS_DISTRO, text)


class _McapWriter(McapWriter):
    """rosbags' MCAP storage with the sender's stamp as publish time and the Jazzy distribution."""

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Write one message record: log time ``timestamp`` [ns], publish time its sender's stamp."""
        self.message_start_time = min(timestamp, self.message_start_time)
        self.message_end_time = max(timestamp, self.message_end_time)
        self.channel_stats[connection.id] += 1
        chunk = self.chunk
        chunk.message_start_time = min(timestamp, chunk.message_start_time)
        chunk.message_end_time = max(timestamp, chunk.message_end_time)
        chunk.msgs[connection.id].append((timestamp, chunk.bio.tell()))
        rec = BytesIO()
        write_uint16(rec, connection.id)
        write_uint32(rec, 0)  # sequence: not kept
        write_uint64(rec, timestamp)
        write_uint64(rec, max(0, leading_stamp_ns(data, timestamp)))
        rec.write(data)
        write_record(chunk.bio, 0x05, rec)
        if chunk.bio.tell() > _CHUNK_BYTES:
            self.close_chunk()

    def close(self, version: int, metadata: str) -> None:
        """Finish the file, its metadata record naming the Jazzy distribution."""
        super().close(version, jazzy_metadata(metadata))


class _Sqlite3Writer(Sqlite3Writer):
    """rosbags' sqlite3 storage, its metadata table naming the Jazzy distribution."""

    def close(self, version: int, metadata: str) -> None:
        """Commit and close, the metadata naming the Jazzy distribution."""
        super().close(version, jazzy_metadata(metadata))


class JazzyWriter(Writer):
    """rosbags' :class:`~rosbags.rosbag2.Writer` writing the Jazzy distribution and MCAP publish times."""

    STORAGE_PLUGINS = {  # noqa: RUF012 (the base class's class attribute, replaced)
        StoragePlugin.SQLITE3: _Sqlite3Writer,
        StoragePlugin.MCAP: _McapWriter,
    }

    def close(self) -> None:
        """Close the storage and write ``metadata.yaml`` with ``ros_distro`` :data:`ROS_DISTRO`."""
        super().close()
        text = self.metapath.read_text("utf8")
        tmp = self.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(jazzy_metadata(text), "utf8")
        tmp.replace(self.metapath)

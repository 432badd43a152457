"""rosbags' storage writers as rosbag2 (Jazzy) writes its files, with chunk CRCs (no rclpy).

:class:`StorageWriter` is a rosbags ``Writer`` on two storages: MCAP with rosbag2's channel
metadata (``offered_qos_profiles``, ``topic_type_hash``) and the CRC-32 of every chunk (rosbags
writes 0, "not computed"; with it, a reader detects corrupted bytes instead of decoding wrong
numbers), and sqlite3 with rosbag2's ``resilient`` preset, committing as it grows. Both embed
the bag's metadata when a file is closed (:func:`embed_metadata`).
"""

from binascii import crc32
from io import BytesIO
from pathlib import Path
import struct
from typing import Any, Optional

from rosbags.interfaces import Connection
from rosbags.rosbag2 import CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from flexlink_msgs_py.bag.metadata import bag_metadata, dump_yaml, ROS_DISTRO

__all__ = ['StorageWriter', 'embed_metadata', 'SQLITE_COMMIT_MESSAGES']

#: sqlite3 storage commits after this many messages (and on every flush).
SQLITE_COMMIT_MESSAGES = 1000

#: Byte offset of ``uncompressed_crc`` in an MCAP chunk record.
_CHUNK_CRC_OFFSET = 1 + 8 + 3 * 8


class _McapStorage(McapWriter):
    """rosbags' MCAP storage with rosbag2's channel metadata and embedded bag metadata."""

    #: Bag metadata (YAML text) to embed at close instead of the one rosbags builds.
    final_metadata: Optional[str] = None

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        # rosbag2_storage_mcap: metadata offered_qos_profiles and topic_type_hash
        metadata = BytesIO()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest)):
            write_string(metadata, key)
            write_string(metadata, value)
        self.channels.append(Channel(
            connection.id, connection.msgtype, connection.topic,
            connection.ext.serialization_format,  # type: ignore[union-attr]  # a rosbag2 one
            metadata.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def close_chunk(self) -> None:
        """Close the chunk as rosbags does, then fill in its ``uncompressed_crc``.

        rosbags writes 0 ("not computed"); with the CRC-32 of the chunk's records, a reader
        (rosbags itself, the ``mcap`` library, ``mcap doctor``) detects corrupted bytes instead
        of decoding wrong numbers.
        """
        records = self.chunk.bio.getvalue()
        start = self.bio.tell()
        super().close_chunk()
        end = self.bio.tell()
        # Chunk record: opcode (1), length (8), message_start_time, message_end_time,
        # uncompressed_size (8 each), then uncompressed_crc (uint32).
        self.bio.seek(start + _CHUNK_CRC_OFFSET)
        self.bio.write(struct.pack('<I', crc32(records)))
        self.bio.seek(end)

    def flush(self) -> None:
        """Write the buffered records to the file (a SIGKILL then loses nothing written)."""
        if self.chunk.bio.tell():
            self.close_chunk()
        self.bio.flush()

    def close(self, version: int, metadata: str) -> None:
        super().close(version, self.final_metadata or metadata)


class _SqliteStorage(Sqlite3Writer):
    """rosbags' sqlite3 storage committing as it grows, with rosbag2's embedded metadata."""

    final_metadata: Optional[str] = None

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        # rosbag2's 'resilient' storage preset: a commit is cheap (no fsync) and survives a
        # killed process; the write-ahead log is folded into the file at close
        self.conn.execute('PRAGMA journal_mode=WAL')
        self.conn.execute('PRAGMA synchronous=NORMAL')
        self.conn.execute('UPDATE schema SET ros_distro = ?', (ROS_DISTRO,))
        self.conn.commit()
        self._pending = 0

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        super().write(connection, timestamp, data)
        self._pending += 1
        if self._pending >= SQLITE_COMMIT_MESSAGES:
            self.flush()

    def flush(self) -> None:
        """Commit the rows written so far."""
        self.conn.commit()
        self._pending = 0

    def close(self, version: int, metadata: str) -> None:
        self.cursor.execute('INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)',
                            (version, self.final_metadata or metadata))
        self.conn.commit()
        # the complete file is an ordinary rollback-journal database, readable read-only
        self.conn.execute('PRAGMA journal_mode=DELETE')
        self.conn.close()


class StorageWriter(Writer):
    """rosbags ``Writer`` on the storages above."""

    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: _SqliteStorage, StoragePlugin.MCAP: _McapStorage}
    #: The open storage: one of the two above (rosbags' ``Writer`` types it as its own).
    storage: Optional[_McapStorage | _SqliteStorage]

    def close(self) -> None:
        """Close the storage file with the metadata :func:`embed_metadata` set.

        rosbags' ``close`` would build its own metadata twice (YAML, a third of the recorder's
        time at every roll-over) for a ``metadata.yaml`` in the chunk's folder that the bag
        writer deletes and an embedded text the storages replace; with embedded metadata set,
        neither is built.
        """
        if self.storage is None or self.storage.final_metadata is None:
            super().close()
            return
        storage, self.storage = self.storage, None
        storage.close(self.version, storage.final_metadata)  # type: ignore[arg-type]  # set


def embed_metadata(writer: StorageWriter, storage: str, chunks: list[dict[str, Any]],
                   topics: dict[str, tuple[str, str, list[Any]]],
                   custom_data: dict[str, str]) -> None:
    """Set the metadata ``writer`` embeds at close: ``chunks`` (this file last) and jazzy."""
    assert writer.storage is not None  # an open writer
    writer.storage.final_metadata = dump_yaml(bag_metadata(storage, chunks, topics, custom_data))

"""Crash-safe rosbag2 bags of the flexlink topics, written and read with ``rosbags`` (no rclpy).

Layout
------
A bag is an ordinary rosbag2 directory (version 9) holding several storage files
(``<bag>_0.mcap``, ``<bag>_1.mcap``, ... or ``.db3``), all listed in ``metadata.yaml``, so
``ros2 bag info`` / ``ros2 bag play`` and ``rosbags`` read it as one bag.

Crash safety
------------
Messages go into the *open chunk*, a rosbags writer in the hidden sub directory
``_open_chunk_<i>/``. When the simulated time of the per-step topics crosses the next multiple
of the split period (default 1 s of simulated time), the open chunk is closed (a complete,
indexed storage file), moved to ``<bag>_<i>.<ext>`` and ``metadata.yaml`` is rewritten
(atomically) to list all complete chunks. ``metadata.yaml`` therefore always describes a
readable bag; a SIGKILL loses at most the open chunk, one split period. :func:`repair_bag`
salvages what it can of the open chunk (for mcap: every record before the truncation; rosbags
buffers up to 1 MiB in memory, which is lost) into a complete chunk, keeps the damaged original
renamed ``*.damaged`` and rewrites ``metadata.yaml``.

Every chunk also carries the bag's custom data (scenario file and contents) in its embedded
rosbag2 metadata, so ``metadata.yaml`` can be rebuilt even when it is lost.

Conventions of rosbag2 (Jazzy) followed
---------------------------------------
- Topic names are stored fully qualified (``/joint_states``, ``/arm1/joint_states``): the
  recorder passes the resolved names of its subscriptions (``topic_names``). Readers match a
  stored name to the contract by its last name component, so bags with relative names (written
  before this convention) read the same way.
- MCAP channels carry ``offered_qos_profiles`` and ``topic_type_hash`` (the RIHS01 hash of the
  type description) in their metadata, as ``rosbag2_storage_mcap`` writes them; sqlite3 files
  hold the hash in ``topics.type_description_hash`` and ``ros_distro`` in ``schema``.
- The metadata embedded in each storage file (MCAP metadata record ``rosbag2`` /
  ``serialized_metadata``, sqlite3 table ``metadata``) is the bag's metadata as rosbag2's
  writer has it when the file is closed: the files so far, this one under its final name, and
  ``ros_distro: jazzy``.
- sqlite3 storage writes with rosbag2's ``resilient`` preset (``journal_mode=WAL``,
  ``synchronous=NORMAL``; a complete file is switched back to a rollback journal) and
  commits every ``SQLITE_COMMIT_MESSAGES`` messages and on every flush; the
  writer flushes at the first write ``FLUSH_PERIOD_S`` of wall time after the last flush and on
  :meth:`BagWriter.flush` (MCAP: the records rosbags buffers, up to 1 MiB, go to the file).
  A SIGKILL therefore loses about the same with both storages: what arrived since the last
  flush.
"""

from binascii import crc32
from io import BytesIO
import os
from pathlib import Path
import re
import shutil
import sqlite3
import struct
import tempfile
import time

import numpy as np
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.serde import SerdeError
from rosbags.typesys import get_typestore, Stores
import yaml

from . import contract
from .errors import InputError

__all__ = ['BagWriter', 'open_writer', 'read_bag', 'bag_custom_data', 'bag_info',
           'format_bag_info', 'repair_bag', 'deserialize', 'iter_raw', 'typestore',
           'offered_qos_profiles', 'contract_topic', 'fully_qualified', 'STORAGES',
           'BAG_VERSION', 'ROS_DISTRO', 'SQLITE_COMMIT_MESSAGES', 'FLUSH_PERIOD_S', 'BagError',
           'check_bag']

#: rosbag2 metadata version written.
BAG_VERSION = 9


class BagError(InputError):
    """A bag that cannot be read as it is (damaged, incomplete, not a bag)."""


#: Storage name -> (rosbags plugin, file suffix).
STORAGES = {'mcap': (StoragePlugin.MCAP, '.mcap'), 'sqlite3': (StoragePlugin.SQLITE3, '.db3')}
_SUFFIX_STORAGE = {suffix: name for name, (_, suffix) in STORAGES.items()}
_OPEN_PREFIX = '_open_chunk_'
_OPEN_RE = re.compile(r'^_open_chunk_(\d+)$')
_CHUNK_RE = re.compile(r'_(\d+)\.(mcap|db3)$')
_METADATA = 'metadata.yaml'
_TYPESTORE = None
#: ROS distribution written into the bag metadata and the sqlite3 ``schema`` table.
ROS_DISTRO = 'jazzy'
#: sqlite3 storage commits after this many messages (and on every flush).
SQLITE_COMMIT_MESSAGES = 1000
#: A writer flushes (sqlite3: commit; MCAP: buffered records to the file) on the first write
#: after this much wall time [s] since its last flush.
FLUSH_PERIOD_S = 0.2


def fully_qualified(name: str, namespace: str = '/') -> str:
    """The fully qualified name of a contract topic in ``namespace`` (as rcl resolves it).

    Parameters
    ----------
    name : str
        Topic name, relative (``joint_states``) or absolute (``/clock``).
    namespace : str
        Absolute node namespace, ``/`` for the root.

    Returns
    -------
    str
        ``/<namespace>/<name>`` for a relative name, ``name`` for an absolute one.
    """
    if name.startswith('/'):
        return name
    if not namespace.startswith('/'):
        raise ValueError(f'namespace {namespace!r} refused: must be absolute (start with /)')
    return f'{namespace.rstrip("/")}/{name}'


def contract_topic(name: str):
    """The contract topic a stored topic name stands for, matched on its last name component.

    Parameters
    ----------
    name : str
        Topic name as stored in a bag: fully qualified (``/arm1/joint_states``) or, in bags
        written before names were qualified, relative (``joint_states``).

    Returns
    -------
    contract.Topic or None
        The topic of ``contract.TOPICS`` with the same last component, None when there is
        none.
    """
    last = name.rstrip('/').rsplit('/', 1)[-1]
    for topic in contract.TOPICS:
        if topic.name.rsplit('/', 1)[-1] == last:
            return topic
    return None


def typestore():
    """The ROS 2 Jazzy typestore of rosbags (created once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def _qos_time(seconds_nsec):
    return QosTime(*seconds_nsec)


def offered_qos_profiles():
    """Offered QoS of every contract topic as rosbags ``Qos`` (from ``QOS_DESCRIPTION``).

    Durations are ``0 s 0 ns`` (unspecified, the rmw default: infinite deadline, lifespan
    and lease), liveliness automatic.
    """
    desc = contract.QOS_DESCRIPTION
    zero = _qos_time((0, 0))
    return [Qos(history=QosHistory[desc['history'].upper()], depth=int(desc['depth']),
                reliability=QosReliability[desc['reliability'].upper()],
                durability=QosDurability[desc['durability'].upper()], deadline=zero,
                lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
                liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)]


def _stamp_ns(data):
    """Simulated time [ns] of a serialized message whose first field is a Time or Header.

    Parameters
    ----------
    data : bytes
        CDR bytes with the 4-byte encapsulation header.

    Returns
    -------
    int or None
        ``sec * 1e9 + nanosec`` [ns], None when the buffer is too short.
    """
    if len(data) < 12:
        return None
    fmt = '<iI' if data[1] & 1 else '>iI'
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nanosec


def _dump_yaml(obj):
    dumper = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
    return yaml.dump(obj, Dumper=dumper, default_flow_style=False)


def _atomic_write(path, text):
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w', encoding='utf8') as out:
        out.write(text)
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, path)


def _write_metadata(path, storage, chunks, topics, custom_data):
    """Write ``metadata.yaml`` of a bag directory (see :func:`_metadata` for the arguments)."""
    info = _metadata(storage, chunks, topics, custom_data)
    _atomic_write(Path(path) / _METADATA, _dump_yaml({'rosbag2_bagfile_information': info}))


def _metadata(storage, chunks, topics, custom_data):
    """The rosbag2 bag metadata (version 9) of a bag, as a dict.

    Parameters
    ----------
    path : Path
        Bag directory.
    storage : str
        ``'mcap'`` or ``'sqlite3'``.
    chunks : list of dict
        Complete chunks in order, each with ``path`` (file name), ``start`` [ns], ``end`` [ns],
        ``count`` and ``topic_counts`` (dict topic -> count).
    topics : dict
        Topic name -> (msgtype, rihs01 hash, list of rosbags Qos).
    custom_data : dict of str
        Free key-value metadata.

    Returns
    -------
    dict
        The content of ``rosbag2_bagfile_information``; also what rosbag2 embeds in each
        storage file (without that key).
    """
    counted = [c for c in chunks if c['count']]
    start = min((c['start'] for c in counted), default=0)
    end = max((c['end'] for c in counted), default=0)
    totals = {name: 0 for name in topics}
    for chunk in chunks:
        for name, count in chunk['topic_counts'].items():
            totals[name] = totals.get(name, 0) + count
    info = {
        'version': BAG_VERSION,
        'storage_identifier': storage,
        'duration': {'nanoseconds': max(0, end - start)},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(c['count'] for c in chunks),
        'topics_with_message_count': [
            {'topic_metadata': {'name': name, 'type': msgtype, 'serialization_format': 'cdr',
                                'offered_qos_profiles': dump_qos_v9(qos),
                                'type_description_hash': digest},
             'message_count': totals.get(name, 0)}
            for name, (msgtype, digest, qos) in topics.items()],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [c['path'] for c in chunks],
        'files': [{'path': c['path'], 'starting_time': {'nanoseconds_since_epoch': c['start']},
                   'duration': {'nanoseconds': max(0, c['end'] - c['start'])},
                   'message_count': c['count']} for c in chunks],
        'custom_data': {str(k): str(v) for k, v in custom_data.items()} or None,
        'ros_distro': ROS_DISTRO,
    }
    return info


def _contract_topics(topic_names=None):
    """Stored name -> (msgtype, RIHS01 hash, QoS list) of every recorded contract topic.

    ``topic_names`` maps contract names to stored names; missing ones are qualified in the root
    namespace.
    """
    store = typestore()
    names = dict(topic_names or {})
    return {names.get(t.name, fully_qualified(t.name)):
            (t.msgtype, store.hash_rihs01(t.msgtype), offered_qos_profiles())
            for t in contract.RECORDED_TOPICS}


#: Byte offset of ``uncompressed_crc`` in an MCAP chunk record.
_CHUNK_CRC_OFFSET = 1 + 8 + 3 * 8


class _McapStorage(McapWriter):
    """rosbags' MCAP storage with rosbag2's channel metadata and embedded bag metadata."""

    #: Bag metadata (YAML text) to embed at close instead of the one rosbags builds.
    final_metadata = None

    def add_connection(self, connection, offered_qos_profiles):
        # rosbag2_storage_mcap: metadata offered_qos_profiles and topic_type_hash
        metadata = BytesIO()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest)):
            write_string(metadata, key)
            write_string(metadata, value)
        self.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                     connection.ext.serialization_format,
                                     metadata.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def close_chunk(self):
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

    def flush(self):
        """Write the buffered records to the file (a SIGKILL then loses nothing written)."""
        if self.chunk.bio.tell():
            self.close_chunk()
        self.bio.flush()

    def close(self, version, metadata):
        super().close(version, self.final_metadata or metadata)


class _SqliteStorage(Sqlite3Writer):
    """rosbags' sqlite3 storage committing as it grows, with rosbag2's embedded metadata."""

    final_metadata = None

    def __init__(self, path, compression):
        super().__init__(path, compression)
        # rosbag2's 'resilient' storage preset: a commit is cheap (no fsync) and survives a
        # killed process; the write-ahead log is folded into the file at close
        self.conn.execute('PRAGMA journal_mode=WAL')
        self.conn.execute('PRAGMA synchronous=NORMAL')
        self.conn.execute('UPDATE schema SET ros_distro = ?', (ROS_DISTRO,))
        self.conn.commit()
        self._pending = 0

    def write(self, connection, timestamp, data):
        super().write(connection, timestamp, data)
        self._pending += 1
        if self._pending >= SQLITE_COMMIT_MESSAGES:
            self.flush()

    def flush(self):
        """Commit the rows written so far."""
        self.conn.commit()
        self._pending = 0

    def close(self, version, metadata):
        self.cursor.execute('INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)',
                            (version, self.final_metadata or metadata))
        self.conn.commit()
        # the complete file is an ordinary rollback-journal database, readable read-only
        self.conn.execute('PRAGMA journal_mode=DELETE')
        self.conn.close()


class _Writer(Writer):
    """rosbags ``Writer`` on the storages above."""

    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: _SqliteStorage, StoragePlugin.MCAP: _McapStorage}


def _embed(writer, storage, chunks, topics, custom_data):
    """Set the metadata ``writer`` embeds at close: ``chunks`` (this file last) and jazzy."""
    writer.storage.final_metadata = _dump_yaml(_metadata(storage, chunks, topics, custom_data))


class BagWriter:
    """Chunked, crash-safe rosbag2 writer for the contract's recorded topics.

    Parameters
    ----------
    path : str or Path
        Bag directory to create (must not exist, or be empty).
    storage : str
        ``'mcap'`` (default) or ``'sqlite3'``.
    custom_data : dict, optional
        Metadata stored in ``metadata.yaml`` ``custom_data`` and in every chunk; values are
        converted to str. The recorder passes ``scenario_file`` and ``scenario_yaml``.
    split_period_ns : int
        Simulated time per chunk [ns]; chunks cover ``[k P, (k + 1) P)`` of the per-step
        topics' header stamps. 0 disables time splitting.
    split_max_messages : int
        Also roll over after this many messages in one chunk (0 = no limit).
    topic_names : dict, optional
        Contract topic name -> name to store (the recorder passes the fully qualified names
        its subscriptions resolved to); missing topics are stored qualified in the root
        namespace (``/joint_states``).

    Attributes
    ----------
    message_count : int
        Messages written so far (all chunks).
    newest_stamp_ns : int or None
        Newest header stamp [ns] of a per-step topic written.
    """

    def __init__(self, path, storage='mcap', custom_data=None, split_period_ns=1_000_000_000,
                 split_max_messages=0, topic_names=None):
        if storage not in STORAGES:
            raise ValueError(f'storage {storage!r} is not one of {sorted(STORAGES)}')
        if int(split_period_ns) < 0 or int(split_max_messages) < 0:
            raise ValueError('split_period_ns and split_max_messages must be >= 0, found '
                             f'{split_period_ns} and {split_max_messages}')
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise FileExistsError(f'{self.path} exists and is not an empty directory; '
                                  'a bag is never overwritten')
        self.path.mkdir(parents=True, exist_ok=True)
        self.storage = storage
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.split_period_ns = int(split_period_ns)
        self.split_max_messages = int(split_max_messages)
        self._topics = _contract_topics(topic_names)
        self._names = {}
        for stored in self._topics:
            self._names[stored] = stored
            self._names[contract_topic(stored).name] = stored
        self._per_step = {stored for stored in self._topics if contract_topic(stored).per_step}
        self._chunks = []
        self._msgdefs = {}
        self._index = 0
        self._writer = None
        self._connections = {}
        self._chunk_counts = {}
        self._chunk_count = 0
        self._chunk_start = None
        self._chunk_end = None
        self._chunk_lo = None
        self._chunk_hi = None
        self.message_count = 0
        self.newest_stamp_ns = None
        self._closed = False
        self._flushed_at = time.monotonic()
        _write_metadata(self.path, self.storage, self._chunks, self._topics, self.custom_data)
        self._open_chunk()

    @property
    def chunk_count(self):
        """Number of complete chunks on disk."""
        return len(self._chunks)

    def _chunk_name(self, index):
        return f'{self.path.name}_{index}{STORAGES[self.storage][1]}'

    def _open_chunk(self):
        plugin = STORAGES[self.storage][0]
        self._writer = _Writer(self.path / f'{_OPEN_PREFIX}{self._index}', version=BAG_VERSION,
                               storage_plugin=plugin)
        for key, value in self.custom_data.items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        store = typestore()
        self._connections = {}
        for name, (msgtype, digest, qos) in self._topics.items():
            if msgtype not in self._msgdefs:
                self._msgdefs[msgtype] = store.generate_msgdef(msgtype, ros_version=2)[0]
            self._connections[name] = self._writer.add_connection(
                name, msgtype, msgdef=self._msgdefs[msgtype], rihs01=digest,
                serialization_format='cdr', offered_qos_profiles=qos)
        self._chunk_counts = {name: 0 for name in self._topics}
        self._chunk_count = 0
        self._chunk_start = self._chunk_end = None
        self._chunk_lo = self._chunk_hi = None

    def _close_chunk(self):
        writer, self._writer = self._writer, None
        tmpdir = writer.path
        if self._chunk_count == 0:
            writer.abort()
            shutil.rmtree(tmpdir, ignore_errors=True)
            return
        name = self._chunk_name(self._index)
        chunk = {'path': name, 'start': self._chunk_start, 'end': self._chunk_end,
                 'count': self._chunk_count, 'topic_counts': self._chunk_counts}
        _embed(writer, self.storage, self._chunks + [chunk], self._topics, self.custom_data)
        writer.close()
        src = writer.path / f'{tmpdir.name}{STORAGES[self.storage][1]}'
        os.replace(src, self.path / name)
        (tmpdir / _METADATA).unlink(missing_ok=True)
        shutil.rmtree(tmpdir, ignore_errors=True)
        self._chunks.append(chunk)
        self._index += 1
        _write_metadata(self.path, self.storage, self._chunks, self._topics, self.custom_data)

    def roll_over(self):
        """Close the open chunk (complete file, metadata rewritten) and open the next one."""
        if self._closed:
            raise RuntimeError(f'bag {self.path} is closed')
        self._close_chunk()
        self._open_chunk()

    def write(self, topic_name, t_ns_receive, raw_cdr_bytes):
        """Write one serialized message.

        Parameters
        ----------
        topic_name : str
            A name of ``contract.RECORDED_TOPICS`` (contract spelling) or the name it is
            stored under.
        t_ns_receive : int
            Log (receive) time [ns].
        raw_cdr_bytes : bytes
            Serialized message, written untouched.

        Returns
        -------
        bool
            True when a chunk was completed (rolled over) before this message.
        """
        if self._closed:
            raise RuntimeError(f'bag {self.path} is closed')
        stored = self._names.get(topic_name)
        if stored is None:
            raise KeyError(f'topic {topic_name!r} is not a recorded topic of the contract')
        topic_name = stored
        rolled = False
        if topic_name in self._per_step:
            stamp = _stamp_ns(raw_cdr_bytes)
            if stamp is not None:
                rolled = self._maybe_roll(stamp)
                if self.newest_stamp_ns is None or stamp > self.newest_stamp_ns:
                    self.newest_stamp_ns = stamp
        if (not rolled and self.split_max_messages
                and self._chunk_count >= self.split_max_messages):
            self.roll_over()
            rolled = True
        t_ns = int(t_ns_receive)
        self._writer.write(self._connections[topic_name], t_ns, raw_cdr_bytes)
        if time.monotonic() - self._flushed_at >= FLUSH_PERIOD_S:
            self.flush()
        self._chunk_counts[topic_name] += 1
        self._chunk_count += 1
        self.message_count += 1
        self._chunk_start = t_ns if self._chunk_start is None else min(self._chunk_start, t_ns)
        self._chunk_end = t_ns if self._chunk_end is None else max(self._chunk_end, t_ns)
        return rolled

    def _maybe_roll(self, stamp):
        period = self.split_period_ns
        if not period:
            return False
        rolled = False
        if self._chunk_hi is not None and self._chunk_count and (
                stamp >= self._chunk_hi or stamp < self._chunk_lo - period):
            self.roll_over()
            rolled = True
        if self._chunk_hi is None:
            self._chunk_lo = (stamp // period) * period
            self._chunk_hi = self._chunk_lo + period
        return rolled

    def flush(self):
        """Make what was written so far survive a SIGKILL of this process.

        sqlite3: commit; MCAP: write the buffered records to the file. The open chunk stays
        open (a killed recorder's open chunk is salvaged by :func:`repair_bag`).
        """
        self._flushed_at = time.monotonic()
        if not self._closed and self._writer is not None:
            self._writer.storage.flush()

    def close(self):
        """Close the open chunk and write the final ``metadata.yaml`` (idempotent)."""
        if self._closed:
            return
        self._close_chunk()
        self._closed = True

    @property
    def closed(self):
        """True after :meth:`close`."""
        return self._closed

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False


def open_writer(path, storage='mcap', custom_data=None, split_period_ns=1_000_000_000,
                split_max_messages=0, topic_names=None):
    """Create a bag for ``contract.RECORDED_TOPICS``; see :class:`BagWriter`.

    Parameters
    ----------
    path : str or Path
        Bag directory (created).
    storage : str
        ``'mcap'`` or ``'sqlite3'``.
    custom_data : dict, optional
        For example ``{'scenario_file': ..., 'scenario_yaml': ...}``.
    split_period_ns : int
        Simulated time per chunk [ns].
    split_max_messages : int
        Message count per chunk, 0 = unlimited.
    topic_names : dict, optional
        Contract name -> stored (fully qualified) name.

    Returns
    -------
    BagWriter
    """
    return BagWriter(path, storage, custom_data, split_period_ns, split_max_messages,
                     topic_names)


# --- reading ------------------------------------------------------------------------------------

def iter_raw(path):
    """Yield ``(topic, msgtype, t_ns_log, raw_bytes)`` of a bag directory or storage file."""
    with Reader(Path(path)) as reader:
        for connection, t_ns, data in reader.messages():
            yield connection.topic, connection.msgtype, t_ns, bytes(data)


def deserialize(raw, msgtype):
    """Deserialize CDR bytes with the Jazzy typestore, tolerating Fast CDR tail padding.

    Fast CDR (rclpy ``serialize_message`` and Fast DDS) can leave up to 8 bytes after the
    last field (measured: a JointState with empty ``velocity`` and ``effort``: 212 bytes, 204
    used); rosbags 0.11.9 ``deserialize_cdr`` refuses more than 3. This function accepts up
    to 15 trailing bytes.

    Parameters
    ----------
    raw : bytes
        Serialized message with its 4-byte encapsulation header.
    msgtype : str
        ROS type name.

    Returns
    -------
    object
        rosbags message object.
    """
    store = typestore()
    try:
        return store.deserialize_cdr(raw, msgtype)
    except SerdeError:
        if len(raw) < 4 or bytes(raw[:2]) not in (b'\x00\x00', b'\x00\x01'):
            raise
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    message, pos = func(memoryview(raw)[4:], 0, msgdef.cls, store)
    if pos + 4 + 15 < len(raw):
        raise SerdeError(f'CDR message size mismatch for {msgtype!r}: {len(raw)} bytes, '
                         f'{pos + 4} used')
    return message


def to_plain(value):
    """A deserialised message as plain Python data (dicts, lists, numbers), comparable with ==.

    Parameters
    ----------
    value : object
        A rosbags message (a dataclass), a NumPy array, a list or a scalar.
    """
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    fields = getattr(value, '__dataclass_fields__', None)
    if fields is not None:
        return {name: to_plain(getattr(value, name)) for name in fields}
    return value


def read_bag(path, names: str = 'contract') -> dict:
    """Read a whole bag and deserialize it with the Jazzy typestore.

    Parameters
    ----------
    path : str or Path
        Bag directory (or one storage file).
    names : str
        ``'contract'`` (default): a topic of the contract is keyed by its name as spelled in
        ``contract.py`` (``joint_states``), whatever namespace it was recorded in and whether
        the bag stores it fully qualified (``/arm1/joint_states``) or relative (older bags);
        it is matched on the last name component. Other topics keep their stored names.
        ``'stored'``: every topic keyed by the name stored in the bag.

    Returns
    -------
    dict
        Topic name -> list of ``(t_ns_log [ns], message)`` in log-time order; every topic of
        the bag appears, possibly with an empty list.
    """
    if names not in ('contract', 'stored'):
        raise ValueError(f'names {names!r} refused: must be contract or stored')

    def key(topic):
        known = contract_topic(topic) if names == 'contract' else None
        return topic if known is None else known.name

    result = {}
    try:
        with Reader(Path(path)) as reader:
            for connection in reader.connections:
                result.setdefault(key(connection.topic), [])
            for connection, t_ns, data in reader.messages():
                result[key(connection.topic)].append(
                    (t_ns, deserialize(bytes(data), connection.msgtype)))
    except (ReaderError, SerdeError, struct.error, ValueError, KeyError, IndexError,
            OSError, sqlite3.DatabaseError, EOFError, MemoryError, OverflowError) as error:
        raise BagError(f'{path}: bag cannot be read ({" ".join(str(error).split())}); '
                       f'flexlink bag repair {path} keeps what is readable') from None
    return result


def _load_metadata(path):
    text = (Path(path) / _METADATA).read_text()
    return yaml.safe_load(text)['rosbag2_bagfile_information']


def bag_custom_data(path):
    """``custom_data`` of a bag directory (dict of str, empty when there is none)."""
    return dict(_load_metadata(path).get('custom_data') or {})


def bag_info(path):
    """Summary of a bag directory.

    Returns
    -------
    dict
        ``storage``, ``files`` (list of names), ``message_count``, ``start_ns``,
        ``duration_s`` [s, log time], ``topics`` (name -> dict ``type``, ``count``,
        ``offered_qos_profiles``) and ``custom_data`` keys.
    """
    meta = _load_metadata(path)
    topics = {}
    for entry in meta.get('topics_with_message_count', []):
        topic = entry['topic_metadata']
        topics[topic['name']] = {'type': topic['type'], 'count': entry['message_count'],
                                 'offered_qos_profiles': topic.get('offered_qos_profiles')}
    return {'storage': meta['storage_identifier'], 'files': list(meta['relative_file_paths']),
            'message_count': meta['message_count'],
            'start_ns': meta['starting_time']['nanoseconds_since_epoch'],
            'duration_s': meta['duration']['nanoseconds'] * 1e-9, 'topics': topics,
            'custom_data': sorted((meta.get('custom_data') or {}).keys())}


def format_bag_info(info):
    """Human-readable text of a :func:`bag_info` dict."""
    lines = [f'storage:  {info["storage"]}', f'files:    {len(info["files"])}',
             f'messages: {info["message_count"]}', f'duration: {info["duration_s"]:.3f} s',
             f'custom:   {", ".join(info["custom_data"]) or "-"}', 'topics:']
    width = max((len(n) for n in info['topics']), default=0)
    for name, topic in info['topics'].items():
        lines.append(f'  {name:<{width}}  {topic["count"]:>8}  {topic["type"]}')
    return '\n'.join(lines)


# --- repair -------------------------------------------------------------------------------------

def _read_str(buf, pos):
    (n,) = struct.unpack_from('<I', buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _mcap_records(buf, channels, out):
    """Parse mcap records of ``buf`` until the end or a truncation; fill channels and out."""
    pos = 0
    end = len(buf)
    while pos + 9 <= end:
        opcode = buf[pos]
        (length,) = struct.unpack_from('<Q', buf, pos + 1)
        start, stop = pos + 9, pos + 9 + length
        if stop > end:
            break
        body = buf[start:stop]
        if opcode == 0x04:
            (cid, _) = struct.unpack_from('<HH', body, 0)
            topic, _ = _read_str(body, 4)
            channels[cid] = topic
        elif opcode == 0x05:
            cid, _, log_time, _ = struct.unpack_from('<HIQQ', body, 0)
            if cid in channels:
                out.append((channels[cid], log_time, bytes(body[22:])))
        elif opcode == 0x06:
            compression, cpos = _read_str(body, 28)
            (size,) = struct.unpack_from('<Q', body, cpos)
            records = body[cpos + 8:cpos + 8 + size]
            if compression == 'zstd':
                try:
                    from compression import zstd
                except ImportError:
                    from backports import zstd
                records = zstd.decompress(records)
            elif compression:
                break
            (crc,) = struct.unpack_from('<I', body, 24)
            if crc and crc32(records) != crc:
                pos = stop
                continue  # corrupted bytes: salvage no message of this chunk
            _mcap_records(memoryview(records), channels, out)
        elif opcode == 0x02:
            break
        pos = stop


def _salvage_mcap(file):
    data = memoryview(Path(file).read_bytes())
    out = []
    if bytes(data[:8]) == b'\x89MCAP0\r\n':
        _mcap_records(data[8:], {}, out)
    return out


def _salvage_sqlite(file):
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / Path(file).name
        for extra in ('', '-journal', '-wal', '-shm'):
            src = Path(str(file) + extra)
            if src.exists():
                shutil.copy2(src, Path(str(copy) + extra))
        try:
            con = sqlite3.connect(copy)
            try:
                topics = dict(con.execute('SELECT id, name FROM topics'))
                for topic_id, t_ns, data in con.execute(
                        'SELECT topic_id, timestamp, data FROM messages ORDER BY id'):
                    if topic_id in topics:
                        out.append((topics[topic_id], int(t_ns), bytes(data)))
            finally:
                con.close()
        except sqlite3.DatabaseError:
            pass
    return out


def _scan_chunk(file):
    """Read a complete storage file fully; return its chunk dict and custom data."""
    counts = {}
    start = end = None
    total = 0
    with Reader(Path(file)) as reader:
        topics = {c.topic: (c.msgtype, c.digest, list(getattr(c.ext, 'offered_qos_profiles', [])))
                  for c in reader.connections}
        for connection, t_ns, _ in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            total += 1
            start = t_ns if start is None else min(start, t_ns)
            end = t_ns if end is None else max(end, t_ns)
        custom = dict(getattr(reader, 'custom_data', None) or {})
    return ({'path': Path(file).name, 'start': start or 0, 'end': end or 0, 'count': total,
             'topic_counts': counts}, topics, custom)


def check_bag(path):
    """Problems of a bag directory: files missing, incomplete, damaged or miscounted.

    Every file that ``metadata.yaml`` lists is read through (chunk CRCs checked where the
    file has them).

    Returns
    -------
    list of str
        One line per problem; empty for a sound bag.
    """
    path = Path(path)
    meta = _load_metadata(path)
    expected = {entry['path']: entry.get('message_count')
                for entry in meta.get('files') or []}
    problems = []
    for name in meta.get('relative_file_paths') or []:
        file = path / name
        if not file.is_file():
            problems.append(f'{name}: missing')
            continue
        scanned = _is_complete(file)
        if scanned is None:
            problems.append(f'{name}: damaged or incomplete (cannot be read through)')
        elif expected.get(name) is not None and scanned[0]['count'] != expected[name]:
            problems.append(f'{name}: {scanned[0]["count"]} messages, metadata.yaml says '
                            f'{expected[name]}')
    return problems


def _embedded_custom_data(file, storage):
    """Custom data from the rosbag2 metadata embedded in a complete storage file."""
    text = None
    try:
        if storage == 'sqlite3':
            con = sqlite3.connect(f'file:{file}?mode=ro', uri=True)
            try:
                row = con.execute('SELECT metadata FROM metadata').fetchone()
            finally:
                con.close()
            text = row[0] if row else None
        else:
            data = Path(file).read_bytes()
            key = b'serialized_metadata'
            pos = data.rfind(key)
            if pos >= 0:
                text, _ = _read_str(data, pos + len(key))
    except (sqlite3.DatabaseError, OSError, struct.error, UnicodeDecodeError):
        return {}
    if not text:
        return {}
    try:
        meta = yaml.safe_load(text)
    except Exception:  # noqa: B902 - any YAML failure means no custom data
        return {}
    if isinstance(meta, dict) and 'rosbag2_bagfile_information' in meta:
        meta = meta['rosbag2_bagfile_information']
    return dict((meta or {}).get('custom_data') or {}) if isinstance(meta, dict) else {}


def _is_complete(file):
    try:
        return _scan_chunk(file)
    except Exception:  # noqa: B902 - rosbags raises various errors on damaged files
        return None


def _free_name(path):
    candidate = path
    n = 1
    while candidate.exists():
        candidate = path.with_name(f'{path.name}.{n}')
        n += 1
    return candidate


def _salvaged_topics(messages):
    """Stored name -> (msgtype, hash, QoS) of the contract topics among salvaged messages."""
    store = typestore()
    topics = {}
    for topic, _, _ in messages:
        known = contract_topic(topic)
        if topic not in topics and known is not None and known in contract.RECORDED_TOPICS:
            topics[topic] = (known.msgtype, store.hash_rihs01(known.msgtype),
                             offered_qos_profiles())
    return topics


def _write_salvaged(path, storage, index, messages, custom_data):
    """Write salvaged ``(topic, t_ns, data)`` into a complete chunk ``<bag>_<index>``."""
    suffix = STORAGES[storage][1]
    tmpdir = path / f'_salvage_{index}'
    shutil.rmtree(tmpdir, ignore_errors=True)
    topics = _salvaged_topics(messages)
    target = path / f'{path.name}_{index}{suffix}'
    if target.exists():
        target = _free_name(path / f'{path.name}_{index}_salvaged{suffix}')
    kept = [(topic, t_ns, data) for topic, t_ns, data in messages if topic in topics]
    counts = {name: 0 for name in topics}
    for topic, _, _ in kept:
        counts[topic] += 1
    times = [t_ns for _, t_ns, _ in kept]
    chunk = {'path': target.name, 'start': min(times, default=0), 'end': max(times, default=0),
             'count': len(kept), 'topic_counts': counts}
    store = typestore()
    with _Writer(tmpdir, version=BAG_VERSION, storage_plugin=STORAGES[storage][0]) as writer:
        for key, value in custom_data.items():
            writer.set_custom_data(str(key), str(value))
        connections = {name: writer.add_connection(name, msgtype, typestore=store,
                                                   offered_qos_profiles=qos)
                       for name, (msgtype, _, qos) in topics.items()}
        for topic, t_ns, data in kept:
            writer.write(connections[topic], t_ns, data)
        _embed(writer, storage, [chunk], topics, custom_data)
    os.replace(tmpdir / f'{tmpdir.name}{suffix}', target)
    shutil.rmtree(tmpdir, ignore_errors=True)
    return target


def repair_bag(path):
    """Make the remains of a crashed recording readable; never deletes recorded data.

    Complete chunk files are kept as they are. A damaged chunk (the open chunk left in
    ``_open_chunk_<i>/`` or a top-level file that does not read) is salvaged: its readable
    messages (mcap: all records before the truncation; sqlite3: committed rows) are written
    into a complete chunk ``<bag>_<i>.<ext>``, and the damaged file is kept renamed
    ``<name>.damaged``. ``metadata.yaml`` is then rewritten from the chunk files; its custom
    data comes from the old ``metadata.yaml`` or, when that is lost, from the metadata embedded
    in the chunks.

    Parameters
    ----------
    path : str or Path
        Bag directory.

    Returns
    -------
    dict
        ``complete`` (file names kept), ``salvaged`` (dict new file -> messages recovered),
        ``damaged`` (renamed files kept), ``message_count`` (in the repaired bag),
        ``storage``, ``metadata_rewritten`` (bool).
    """
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f'no bag directory at {path}')
    old_custom = None
    storage = None
    try:
        meta = _load_metadata(path)
        old_custom = dict(meta.get('custom_data') or {})
        storage = meta.get('storage_identifier')
    except Exception:  # noqa: B902 - missing or broken metadata.yaml is what we repair
        pass
    open_dirs = sorted((p for p in path.iterdir() if p.is_dir() and _OPEN_RE.match(p.name)),
                       key=lambda p: int(_OPEN_RE.match(p.name).group(1)))
    top = [p for p in path.iterdir() if p.is_file() and p.suffix in _SUFFIX_STORAGE]
    if storage not in STORAGES:
        inner = [q.suffix for d in open_dirs for q in d.iterdir() if q.suffix in _SUFFIX_STORAGE]
        suffixes = {p.suffix for p in top} | set(inner)
        storage = _SUFFIX_STORAGE[suffixes.pop()] if len(suffixes) == 1 else 'mcap'
    suffix = STORAGES[storage][1]
    report = {'storage': storage, 'complete': [], 'salvaged': {}, 'damaged': [],
              'message_count': 0, 'metadata_rewritten': False}

    def index_of(file):
        match = _CHUNK_RE.search(file.name)
        return int(match.group(1)) if match else -1

    chunks = {}
    topics = {}
    damaged = []
    for file in sorted(top, key=index_of):
        scanned = _is_complete(file)
        if scanned is None:
            damaged.append((index_of(file), file))
        else:
            chunks[file.name] = (index_of(file), scanned[0])
            for name, (msgtype, digest, qos) in scanned[1].items():
                topics.setdefault(name, (msgtype, digest, qos or offered_qos_profiles()))
            report['complete'].append(file.name)
    for folder in open_dirs:
        index = int(_OPEN_RE.match(folder.name).group(1))
        for file in [q for q in folder.iterdir() if q.suffix == suffix]:
            # an open sqlite3 file may have a hot journal next to it: always salvaged (its
            # committed rows, read from a rolled-back copy), never moved as it is
            scanned = _is_complete(file) if suffix == '.mcap' else None
            if scanned is not None and scanned[0]['count']:
                target = path / f'{path.name}_{index}{suffix}'
                target = target if not target.exists() else _free_name(target)
                os.replace(file, target)
                chunks[target.name] = (index, _scan_chunk(target)[0])
                report['complete'].append(target.name)
            else:
                damaged.append((index, file))
    if old_custom is None:
        old_custom = {}
        for name in chunks:
            old_custom = _embedded_custom_data(path / name, storage)
            if old_custom:
                break
    used = {index for index, _ in chunks.values()}
    next_index = max(used | {i for i, _ in damaged} | {-1}) + 1
    for index, file in damaged:
        messages = _salvage_mcap(file) if file.suffix == '.mcap' else _salvage_sqlite(file)
        if index < 0 or index in used:
            index, next_index = next_index, next_index + 1
        kept = _free_name(path / f'{file.name}.damaged')
        for extra in ('', '-journal', '-wal', '-shm'):
            src = Path(str(file) + extra)
            if src.exists():
                os.replace(src, Path(str(kept) + extra))
        report['damaged'].append(kept.name)
        if messages:
            target = _write_salvaged(path, storage, index, messages, old_custom)
            chunks[target.name] = (index, _scan_chunk(target)[0])
            report['salvaged'][target.name] = len(messages)
            used.add(index)
    for folder in open_dirs:
        if folder.exists():
            leftovers = [q for q in folder.iterdir() if q.name != _METADATA]
            if not leftovers:
                shutil.rmtree(folder, ignore_errors=True)
    ordered = [chunk for _, chunk in sorted(chunks.values(), key=lambda x: x[0])]
    for chunk in ordered:
        for name in chunk['topic_counts']:
            if name not in topics and contract_topic(name) is not None:
                topics.update(_salvaged_topics([(name, 0, b'')]))
    _write_metadata(path, storage, ordered, topics or _contract_topics(), old_custom)
    report['metadata_rewritten'] = True
    report['message_count'] = sum(c['count'] for c in ordered)
    return report


def main(argv=None):
    """``python -m flexlink_msgs_py.bag info|repair BAG``: print a summary or repair a bag."""
    import argparse
    import json
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument('command', choices=('info', 'repair'))
    parser.add_argument('bag')
    args = parser.parse_args(argv)
    if args.command == 'repair':
        print(json.dumps(repair_bag(args.bag), indent=2))
    print(format_bag_info(bag_info(args.bag)))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

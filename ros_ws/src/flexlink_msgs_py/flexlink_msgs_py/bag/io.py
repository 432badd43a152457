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
readable bag; a SIGKILL loses at most the open chunk, one split period.
:func:`~.repair.repair_bag` salvages what it can of the open chunk (for mcap: every record
before the truncation; rosbags buffers up to 1 MiB in memory, which is lost) into a complete
chunk, keeps the damaged original renamed ``*.damaged`` and rewrites ``metadata.yaml``.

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

Modules
-------
This module writes (:class:`BagWriter`) and reads (:func:`read_bag`, :func:`iter_raw`) bags
and re-exports the rest: names, QoS and metadata from :mod:`.metadata`, the storage
writers from :mod:`.storage`, checking and repair from :mod:`.repair`.
"""

from enum import Enum
import os
from pathlib import Path
import shutil
import sqlite3
import struct
import time
from types import TracebackType
from typing import Any, Callable, Generator, Literal, Mapping

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosbags.serde import SerdeError

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag.metadata import (
    BAG_VERSION, bag_custom_data, bag_info, BagError, contract_topic, format_bag_info,
    fully_qualified, message_definition, METADATA_FILE, offered_qos_profiles, OPEN_PREFIX,
    recorded_topics, ROS_DISTRO, stamp_ns, STORAGES, typestore, write_metadata)
from flexlink_msgs_py.bag.repair import check_bag, repair_bag
from flexlink_msgs_py.bag.storage import embed_metadata, SQLITE_COMMIT_MESSAGES, StorageWriter

__all__ = ['BagWriter', 'open_writer', 'read_bag', 'bag_custom_data', 'bag_info',
           'format_bag_info', 'repair_bag', 'deserialize', 'iter_raw', 'typestore',
           'offered_qos_profiles', 'contract_topic', 'fully_qualified', 'to_plain', 'STORAGES',
           'BAG_VERSION', 'ROS_DISTRO', 'SQLITE_COMMIT_MESSAGES', 'FLUSH_PERIOD_S', 'BagError',
           'check_bag', 'simulated_span', 'Pace', 'PlaybackClock', 'is_stamped']

#: Messages between two calls of :func:`read_bag`'s ``progress``.
PROGRESS_MESSAGES = 20_000
#: A writer flushes (sqlite3: commit; MCAP: buffered records to the file) on the first write
#: after this much wall time [s] since its last flush.
FLUSH_PERIOD_S = 0.2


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

    def __init__(self, path: str | Path, storage: str = 'mcap',
                 custom_data: Mapping[str, object] | None = None,
                 split_period_ns: int = 1_000_000_000, split_max_messages: int = 0,
                 topic_names: Mapping[str, str] | None = None) -> None:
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
        self._topics = recorded_topics(topic_names)
        self._names: dict[str, str] = {}
        for stored in self._topics:
            self._names[stored] = stored
            self._names[contract_topic(stored).name] = stored  # type: ignore[union-attr]
        self._per_step = {stored for stored in self._topics
                          if contract_topic(stored).per_step}  # type: ignore[union-attr]
        self._chunks: list[dict[str, Any]] = []
        self._index = 0
        self._writer: StorageWriter | None = None
        self._connections: dict[str, Any] = {}
        self._chunk_counts: dict[str, int] = {}
        self._chunk_count = 0
        self._chunk_start: int | None = None
        self._chunk_end: int | None = None
        self._chunk_lo: int | None = None
        self._chunk_hi: int | None = None
        self.message_count = 0
        self.newest_stamp_ns: int | None = None
        self._closed = False
        self._flushed_at = time.monotonic()
        write_metadata(self.path, self.storage, self._chunks, self._topics, self.custom_data)
        self._open_chunk()

    @property
    def chunk_count(self) -> int:
        """Number of complete chunks on disk."""
        return len(self._chunks)

    def _chunk_name(self, index: int) -> str:
        return f'{self.path.name}_{index}{STORAGES[self.storage][1]}'

    def _open_chunk(self) -> None:
        plugin = STORAGES[self.storage][0]
        self._writer = StorageWriter(self.path / f'{OPEN_PREFIX}{self._index}',
                                     version=BAG_VERSION, storage_plugin=plugin)
        for key, value in self.custom_data.items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        self._connections = {}
        for name, (msgtype, digest, qos) in self._topics.items():
            self._connections[name] = self._writer.add_connection(
                name, msgtype, msgdef=message_definition(msgtype), rihs01=digest,
                serialization_format='cdr', offered_qos_profiles=qos)
        self._chunk_counts = {name: 0 for name in self._topics}
        self._chunk_count = 0
        self._chunk_start = self._chunk_end = None
        self._chunk_lo = self._chunk_hi = None

    def _close_chunk(self) -> None:
        writer: StorageWriter
        writer, self._writer = self._writer, None  # type: ignore[assignment]  # a chunk is open
        tmpdir = writer.path
        if self._chunk_count == 0:
            writer.abort()
            shutil.rmtree(tmpdir, ignore_errors=True)
            return
        name = self._chunk_name(self._index)
        chunk = {'path': name, 'start': self._chunk_start, 'end': self._chunk_end,
                 'count': self._chunk_count, 'topic_counts': self._chunk_counts}
        embed_metadata(writer, self.storage, self._chunks + [chunk], self._topics,
                       self.custom_data)
        writer.close()
        src = writer.path / f'{tmpdir.name}{STORAGES[self.storage][1]}'
        os.replace(src, self.path / name)
        (tmpdir / METADATA_FILE).unlink(missing_ok=True)
        shutil.rmtree(tmpdir, ignore_errors=True)
        self._chunks.append(chunk)
        self._index += 1
        write_metadata(self.path, self.storage, self._chunks, self._topics, self.custom_data)

    def roll_over(self) -> None:
        """Close the open chunk (complete file, metadata rewritten) and open the next one."""
        if self._closed:
            raise RuntimeError(f'bag {self.path} is closed')
        self._close_chunk()
        self._open_chunk()

    def write(self, topic_name: str, t_ns_receive: int, raw_cdr_bytes: bytes) -> bool:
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
            stamp = stamp_ns(raw_cdr_bytes)
            if stamp is not None:
                rolled = self._maybe_roll(stamp)
                if self.newest_stamp_ns is None or stamp > self.newest_stamp_ns:
                    self.newest_stamp_ns = stamp
        if (not rolled and self.split_max_messages
                and self._chunk_count >= self.split_max_messages):
            self.roll_over()
            rolled = True
        t_ns = int(t_ns_receive)
        self._writer.write(  # type: ignore[union-attr]  # open until closed
            self._connections[topic_name], t_ns, raw_cdr_bytes)
        if time.monotonic() - self._flushed_at >= FLUSH_PERIOD_S:
            self.flush()
        self._chunk_counts[topic_name] += 1
        self._chunk_count += 1
        self.message_count += 1
        self._chunk_start = t_ns if self._chunk_start is None else min(self._chunk_start, t_ns)
        self._chunk_end = t_ns if self._chunk_end is None else max(self._chunk_end, t_ns)
        return rolled

    def _maybe_roll(self, stamp: int) -> bool:
        period = self.split_period_ns
        if not period:
            return False
        rolled = False
        if self._chunk_hi is not None and self._chunk_count and (
                stamp >= self._chunk_hi
                or stamp < self._chunk_lo - period):  # type: ignore[operator]  # set with hi
            self.roll_over()
            rolled = True
        if self._chunk_hi is None:
            self._chunk_lo = (stamp // period) * period
            self._chunk_hi = self._chunk_lo + period
        return rolled

    def flush(self) -> None:
        """Make what was written so far survive a SIGKILL of this process.

        sqlite3: commit; MCAP: write the buffered records to the file. The open chunk stays
        open (a killed recorder's open chunk is salvaged by :func:`~.repair.repair_bag`).
        """
        self._flushed_at = time.monotonic()
        if not self._closed and self._writer is not None:
            self._writer.storage.flush()  # type: ignore[union-attr]  # open writer

    def close(self) -> None:
        """Close the open chunk and write the final ``metadata.yaml`` (idempotent)."""
        if self._closed:
            return
        self._close_chunk()
        self._closed = True

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        self.close()
        return False


def open_writer(path: str | Path, storage: str = 'mcap',
                custom_data: Mapping[str, object] | None = None,
                split_period_ns: int = 1_000_000_000, split_max_messages: int = 0,
                topic_names: Mapping[str, str] | None = None) -> BagWriter:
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


class Pace(str, Enum):
    """The time a bag is played by (``bag_player`` parameter ``pace``)."""

    #: The messages' header stamps: ``rate`` 1 plays the run in its simulated time.
    SIMULATED = 'simulated'
    #: The log times: the pace at which the run was recorded.
    RECORDED = 'recorded'


#: First fields of the message definitions whose stamp :func:`stamp_ns` reads.
_STAMP_FIRST = ('std_msgs/Header ', 'builtin_interfaces/Time ')


def is_stamped(msgtype: str) -> bool:
    """True when a message of ``msgtype`` starts with a Header or a Time."""
    try:
        return message_definition(msgtype).startswith(_STAMP_FIRST)
    except (KeyError, ValueError):
        return False


class PlaybackClock:
    """The time each message of a bag is played at, by :class:`Pace`.

    Parameters
    ----------
    stamped : mapping
        Stored topic name -> True when its messages start with a Header or a Time
        (:func:`is_stamped`).
    pace : Pace or str

    Notes
    -----
    With ``Pace.SIMULATED`` a message is played at its own stamp, or, without one, at the
    newest stamp seen (None before the first): the time never goes back, so the messages
    stay in their recorded order. With ``Pace.RECORDED`` every message is played at its log
    time.
    """

    def __init__(self, stamped: Mapping[str, bool], pace: Pace | str = Pace.SIMULATED) -> None:
        self.stamped = dict(stamped)
        self.pace = Pace(pace)
        self.now_ns: int | None = None

    def time_ns(self, topic: str, log_ns: int, data: bytes) -> int | None:
        """Play time [ns] of one message (None: at once, no stamp seen yet)."""
        if self.pace == Pace.RECORDED:
            return log_ns
        stamp = stamp_ns(data) if self.stamped.get(topic) else None
        if stamp is not None and stamp >= 0 and (self.now_ns is None or stamp > self.now_ns):
            self.now_ns = stamp
        return self.now_ns


def simulated_span(path: str | Path) -> tuple[int, int] | None:
    """First and last simulated time of a bag's plant states, from their header stamps.

    Parameters
    ----------
    path : str or Path
        Bag directory (or one storage file).

    Returns
    -------
    (int, int) or None
        The smallest and largest ``joint_states`` header stamp [ns] (the plant publishes one
        per step, stamped with the step's simulated instant); None when the bag holds no
        plant state. The bytes are read, not deserialized.
    """
    first: int | None = None
    last: int | None = None
    for topic, _, _, data in iter_raw(path):
        known = contract_topic(topic)
        if known is None or known.name != contract.JOINT_STATES.name:
            continue
        stamp = stamp_ns(data)
        if stamp is None:
            continue
        first = stamp if first is None else min(first, stamp)
        last = stamp if last is None else max(last, stamp)
    return None if first is None else (first, last)  # type: ignore[return-value]  # both set


def iter_raw(path: str | Path) -> Generator[tuple[str, str, int, bytes], None, None]:
    """Yield ``(topic, msgtype, t_ns_log, raw_bytes)`` of a bag directory or storage file."""
    with Reader(Path(path)) as reader:
        for connection, t_ns, data in reader.messages():
            yield connection.topic, connection.msgtype, t_ns, bytes(data)


def deserialize(raw: bytes, msgtype: str) -> Any:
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


def to_plain(value: object) -> object:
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


def read_bag(path: str | Path, names: str = 'contract',
             progress: Callable[[int, int], object] | None = None
             ) -> dict[str, list[tuple[int, Any]]]:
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
    progress : callable, optional
        ``progress(read, total)`` every :data:`PROGRESS_MESSAGES` messages (counts).

    Returns
    -------
    dict
        Topic name -> list of ``(t_ns_log [ns], message)`` in log-time order; every topic of
        the bag appears, possibly with an empty list.
    """
    if names not in ('contract', 'stored'):
        raise ValueError(f'names {names!r} refused: must be contract or stored')

    def key(topic: str) -> str:
        known = contract_topic(topic) if names == 'contract' else None
        return topic if known is None else known.name

    result: dict[str, list[tuple[int, Any]]] = {}
    try:
        with Reader(Path(path)) as reader:
            for connection in reader.connections:
                result.setdefault(key(connection.topic), [])
            total = reader.message_count
            for count, (connection, t_ns, data) in enumerate(reader.messages(), 1):
                result[key(connection.topic)].append(
                    (t_ns, deserialize(bytes(data), connection.msgtype)))
                if progress is not None and count % PROGRESS_MESSAGES == 0:
                    progress(count, total)
    except (ReaderError, SerdeError, struct.error, ValueError, KeyError, IndexError,
            OSError, sqlite3.DatabaseError, EOFError, MemoryError, OverflowError) as error:
        raise BagError(f'{path}: bag cannot be read ({" ".join(str(error).split())}); '
                       f'flexlink bag repair {path} keeps what is readable') from None
    return result

"""Check a bag and make the remains of a crashed recording readable (no rclpy).

:func:`check_bag` reads every file ``metadata.yaml`` lists (chunk CRCs checked where the file
has them). :func:`repair_bag` keeps complete chunks, salvages the readable messages of a damaged
or still open one into a complete chunk, keeps the damaged file renamed ``*.damaged`` and
rewrites ``metadata.yaml``; recorded data is never deleted. MCAP files are salvaged with the
``mcap`` library's stream reader: every record before a truncation, no message of a chunk whose
CRC does not match.
"""

from io import BytesIO
import os
from pathlib import Path
import shutil
import sqlite3
import struct
import tempfile
from typing import Any, Iterable, Iterator

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Message, Metadata
from mcap.stream_reader import breakup_chunk, CRCValidationError, StreamReader
from rosbags.rosbag2 import Reader
import yaml

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag.metadata import (
    BAG_VERSION, CHUNK_RE, contract_topic, load_metadata, METADATA_FILE, offered_qos_profiles,
    OPEN_RE, recorded_topics, STORAGES, SUFFIX_STORAGE, typestore, write_metadata)
from flexlink_msgs_py.bag.storage import embed_metadata, StorageWriter

__all__ = ['check_bag', 'repair_bag']

#: What a damaged MCAP file can raise while it is read record by record (``struct.error``:
#: a record cut inside a fixed-size field, as a full disk leaves it).
_READ_ERRORS = (McapError, EOFError, ValueError, OSError, MemoryError, OverflowError,
                UnicodeDecodeError, struct.error, IndexError)


def _mcap_records(data: bytes) -> Iterator[Any]:
    """The records of the MCAP bytes ``data`` up to the end or the first damaged record."""
    reader = StreamReader(BytesIO(data), skip_magic=True, emit_chunks=True,
                          record_size_limit=len(data))
    records = reader.records
    while True:
        try:
            yield next(records)
        except StopIteration:
            return
        except _READ_ERRORS:
            return


def _salvage_mcap(file: str | Path) -> list[tuple[str, int, bytes]]:
    """``(topic, t_ns, data)`` of every message before a truncation, in file order."""
    data = Path(file).read_bytes()
    out: list[tuple[str, int, bytes]] = []
    if data[:8] != b'\x89MCAP0\r\n':
        return out
    channels: dict[int, str] = {}

    def take(record: object) -> None:
        if isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Message) and record.channel_id in channels:
            out.append((channels[record.channel_id], record.log_time, bytes(record.data)))

    for record in _mcap_records(data[8:]):
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except CRCValidationError:
                continue  # corrupted bytes: salvage no message of this chunk
            except _READ_ERRORS:
                break  # unsupported compression or a damaged chunk: stop here
            for entry in inner:
                take(entry)
        else:
            take(record)
    return out


def _salvage_sqlite(file: str | Path) -> list[tuple[str, int, bytes]]:
    out: list[tuple[str, int, bytes]] = []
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


def _scan_chunk(file: str | Path
                ) -> tuple[dict[str, Any], dict[str, tuple[str, str, list[Any]]], dict[str, str]]:
    """Read a complete storage file fully; return its chunk dict and custom data."""
    counts: dict[str, int] = {}
    start: int | None = None
    end: int | None = None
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


def check_bag(path: str | Path) -> list[str]:
    """Problems of a bag directory: files missing, incomplete, damaged or miscounted.

    Every file that ``metadata.yaml`` lists is read through (chunk CRCs checked where the
    file has them).

    Returns
    -------
    list of str
        One line per problem; empty for a sound bag.
    """
    path = Path(path)
    meta = load_metadata(path)
    expected = {entry['path']: entry.get('message_count')
                for entry in meta.get('files') or []}
    problems: list[str] = []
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


def _embedded_custom_data(file: str | Path, storage: str) -> dict[str, str]:
    """Custom data from the rosbag2 metadata embedded in a complete storage file."""
    text: str | None = None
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
            for record in _mcap_records(data[8:]):
                if isinstance(record, Metadata) and record.name == 'rosbag2':
                    text = record.metadata.get('serialized_metadata')
    except (sqlite3.DatabaseError, OSError):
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


def _is_complete(file: str | Path
                 ) -> tuple[dict[str, Any], dict[str, tuple[str, str, list[Any]]],
                            dict[str, str]] | None:
    try:
        return _scan_chunk(file)
    except Exception:  # noqa: B902 - rosbags raises various errors on damaged files
        return None


def _free_name(path: Path) -> Path:
    candidate = path
    n = 1
    while candidate.exists():
        candidate = path.with_name(f'{path.name}.{n}')
        n += 1
    return candidate


def _salvaged_topics(messages: Iterable[tuple[str, int, bytes]]
                     ) -> dict[str, tuple[str, str, list[Any]]]:
    """Stored name -> (msgtype, hash, QoS) of the contract topics among salvaged messages."""
    store = typestore()
    topics: dict[str, tuple[str, str, list[Any]]] = {}
    for topic, _, _ in messages:
        known = contract_topic(topic)
        if topic not in topics and known is not None and known in contract.RECORDED_TOPICS:
            topics[topic] = (known.msgtype, store.hash_rihs01(known.msgtype),
                             offered_qos_profiles())
    return topics


def _write_salvaged(path: Path, storage: str, index: int,
                    messages: list[tuple[str, int, bytes]], custom_data: dict[str, str]) -> Path:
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
    with StorageWriter(tmpdir, version=BAG_VERSION, storage_plugin=STORAGES[storage][0]) as writer:
        for key, value in custom_data.items():
            writer.set_custom_data(str(key), str(value))
        connections = {name: writer.add_connection(name, msgtype, typestore=store,
                                                   offered_qos_profiles=qos)
                       for name, (msgtype, _, qos) in topics.items()}
        for topic, t_ns, data in kept:
            writer.write(connections[topic], t_ns, data)
        embed_metadata(writer, storage, [chunk], topics, custom_data)
    os.replace(tmpdir / f'{tmpdir.name}{suffix}', target)
    shutil.rmtree(tmpdir, ignore_errors=True)
    return target


def repair_bag(path: str | Path) -> dict[str, Any]:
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
    old_custom: dict[str, str] | None = None
    storage: str | None = None
    try:
        meta = load_metadata(path)
        old_custom = dict(meta.get('custom_data') or {})
        storage = meta.get('storage_identifier')
    except Exception:  # noqa: B902 - missing or broken metadata.yaml is what we repair
        pass

    def open_index(folder: Path) -> int:
        match = OPEN_RE.match(folder.name)
        assert match is not None  # only folders OPEN_RE matched
        return int(match.group(1))

    open_dirs = sorted((p for p in path.iterdir() if p.is_dir() and OPEN_RE.match(p.name)),
                       key=open_index)
    top = [p for p in path.iterdir() if p.is_file() and p.suffix in SUFFIX_STORAGE]
    if storage not in STORAGES:
        inner = [q.suffix for d in open_dirs for q in d.iterdir() if q.suffix in SUFFIX_STORAGE]
        suffixes = {p.suffix for p in top} | set(inner)
        storage = SUFFIX_STORAGE[suffixes.pop()] if len(suffixes) == 1 else 'mcap'
    suffix = STORAGES[storage][1]
    report: dict[str, Any] = {'storage': storage, 'complete': [], 'salvaged': {},
                              'damaged': [], 'message_count': 0, 'metadata_rewritten': False}

    def index_of(file: Path) -> int:
        match = CHUNK_RE.search(file.name)
        return int(match.group(1)) if match else -1

    chunks: dict[str, tuple[int, dict[str, Any]]] = {}
    topics: dict[str, tuple[str, str, list[Any]]] = {}
    damaged: list[tuple[int, Path]] = []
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
        index = open_index(folder)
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
            leftovers = [q for q in folder.iterdir() if q.name != METADATA_FILE]
            if not leftovers:
                shutil.rmtree(folder, ignore_errors=True)
    ordered = [chunk for _, chunk in sorted(chunks.values(), key=lambda x: x[0])]
    for chunk in ordered:
        for name in chunk['topic_counts']:
            if name not in topics and contract_topic(name) is not None:
                topics.update(_salvaged_topics([(name, 0, b'')]))
    write_metadata(path, storage, ordered, topics or recorded_topics(), old_custom)
    report['metadata_rewritten'] = True
    report['message_count'] = sum(c['count'] for c in ordered)
    return report

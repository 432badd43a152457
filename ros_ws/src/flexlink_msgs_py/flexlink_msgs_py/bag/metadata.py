"""Names, QoS and ``metadata.yaml`` of the flexlink bags (rosbag2 version 9; no rclpy).

What the writer (:mod:`.bag`), the storages (:mod:`.storage`) and the repair
(:mod:`.repair`) share: the storages and their file names, how stored topic names map to
the contract, the offered QoS, the rosbag2 metadata written into ``metadata.yaml`` and embedded
in every storage file, and the summary of a bag read from it. The conventions followed are in
the docstring of :mod:`.bag`.
"""

import os
from pathlib import Path
import re
import struct
from typing import Any, Final, Mapping, Optional, TYPE_CHECKING

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import get_typestore, Stores
import yaml

from flexlink_msgs_py import contract
from flexlink_msgs_py.errors import InputError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ['BAG_VERSION', 'BagError', 'STORAGES', 'SUFFIX_STORAGE', 'OPEN_PREFIX', 'OPEN_RE',
           'CHUNK_RE', 'METADATA_FILE', 'ROS_DISTRO', 'fully_qualified', 'contract_topic',
           'typestore', 'message_definition', 'offered_qos_profiles', 'stamp_ns', 'dump_yaml',
           'write_metadata', 'bag_metadata', 'recorded_topics', 'load_metadata',
           'bag_custom_data', 'bag_info', 'format_bag_info']

#: rosbag2 metadata version written.
BAG_VERSION: Final = 9


class BagError(InputError):
    """A bag that cannot be read as it is (damaged, incomplete, not a bag)."""


#: Storage name -> (rosbags plugin, file suffix).
STORAGES = {'mcap': (StoragePlugin.MCAP, '.mcap'), 'sqlite3': (StoragePlugin.SQLITE3, '.db3')}
#: File suffix -> storage name.
SUFFIX_STORAGE = {suffix: name for name, (_, suffix) in STORAGES.items()}
#: Sub directory of the open chunk ``<i>``: ``_open_chunk_<i>``.
OPEN_PREFIX = '_open_chunk_'
OPEN_RE = re.compile(r'^_open_chunk_(\d+)$')
#: Index of a complete chunk file ``<bag>_<i>.<ext>``.
CHUNK_RE = re.compile(r'_(\d+)\.(mcap|db3)$')
#: The bag's metadata file.
METADATA_FILE = 'metadata.yaml'
_TYPESTORE: Optional['Typestore'] = None
#: ROS distribution written into the bag metadata and the sqlite3 ``schema`` table.
ROS_DISTRO = 'jazzy'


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


def contract_topic(name: str) -> contract.Topic | None:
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


def typestore() -> 'Typestore':
    """The ROS 2 Jazzy typestore of rosbags (created once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


_MSGDEFS: dict[str, str] = {}


def message_definition(msgtype: str) -> str:
    """The ``ros2msg`` definition text of ``msgtype``, as the bags' MCAP schemas carry it.

    The text rosbag2 writes: the type's fields, then each type it uses after a separator line
    (``MSG: <type>``), generated from the Jazzy typestore. The bag writer and the Foxglove
    server (:mod:`~flexlink_msgs_py.foxglove.stream`) both take it from here, so a bag and a
    live stream carry the same schema text.

    Parameters
    ----------
    msgtype : str
        ROS type name, for example ``sensor_msgs/msg/JointState``.
    """
    text = _MSGDEFS.get(msgtype)
    if text is None:
        text = _MSGDEFS[msgtype] = typestore().generate_msgdef(msgtype, ros_version=2)[0]
    return text


def _qos_time(seconds_nsec: tuple[int, int]) -> QosTime:
    return QosTime(*seconds_nsec)


def offered_qos_profiles() -> list[Qos]:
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


def stamp_ns(data: bytes) -> int | None:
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
    t_ns: int = sec * 1_000_000_000 + nanosec
    return t_ns


def dump_yaml(obj: object) -> str:
    """YAML text of ``obj`` (block style, the C dumper when available)."""
    dumper = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)
    text: str = yaml.dump(obj, Dumper=dumper, default_flow_style=False)
    return text


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w', encoding='utf8') as out:
        out.write(text)
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, path)


def write_metadata(path: str | Path, storage: str, chunks: list[dict[str, Any]],
                   topics: dict[str, tuple[str, str, list[Qos]]],
                   custom_data: dict[str, str]) -> None:
    """Write ``metadata.yaml`` of a bag directory (see :func:`bag_metadata` for the arguments)."""
    info = bag_metadata(storage, chunks, topics, custom_data)
    _atomic_write(Path(path) / METADATA_FILE, dump_yaml({'rosbag2_bagfile_information': info}))


def bag_metadata(storage: str, chunks: list[dict[str, Any]],
                 topics: dict[str, tuple[str, str, list[Qos]]],
                 custom_data: dict[str, str]) -> dict[str, Any]:
    """The rosbag2 bag metadata (version 9) of a bag, as a dict.

    Parameters
    ----------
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


def recorded_topics(topic_names: Optional[Mapping[str, str]] = None
                    ) -> dict[str, tuple[str, str, list[Qos]]]:
    """Stored name -> (msgtype, RIHS01 hash, QoS list) of every recorded contract topic.

    ``topic_names`` maps contract names to stored names; missing ones are qualified in the root
    namespace.
    """
    store = typestore()
    names = dict(topic_names or {})
    return {names.get(t.name, fully_qualified(t.name)):
            (t.msgtype, store.hash_rihs01(t.msgtype), offered_qos_profiles())
            for t in contract.RECORDED_TOPICS}


#: Largest ``metadata.yaml`` read [bytes] (a bag of thousands of files stays far below).
MAX_METADATA_BYTES = 64 << 20


def load_metadata(path: str | Path) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` of the bag directory ``path``.

    Raises
    ------
    BagError
        ``metadata.yaml`` missing, unreadable, not UTF-8 YAML or without that mapping, naming
        the file.
    """
    from flexlink_msgs_py.yamlfile import read_yaml
    file = Path(path) / METADATA_FILE
    document, _ = read_yaml(file, 'bag metadata', BagError, MAX_METADATA_BYTES)
    info = document.get('rosbag2_bagfile_information') if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{file}: not rosbag2 metadata (no rosbag2_bagfile_information '
                       'mapping)')
    return info


def bag_custom_data(path: str | Path) -> dict[str, str]:
    """``custom_data`` of a bag directory (dict of str, empty when there is none).

    Raises
    ------
    BagError
        As :func:`load_metadata`, or ``custom_data`` not a mapping of text to text.
    """
    custom = load_metadata(path).get('custom_data') or {}
    if not isinstance(custom, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in custom.items()):
        raise BagError(f'{Path(path) / METADATA_FILE}: custom_data must map text to text '
                       '(rosbag2 stores strings)')
    return dict(custom)


def bag_info(path: str | Path) -> dict[str, Any]:
    """Summary of a bag directory.

    Returns
    -------
    dict
        ``storage``, ``files`` (list of names), ``message_count``, ``start_ns``,
        ``duration_s`` [s, log time], ``topics`` (name -> dict ``type``, ``count``,
        ``offered_qos_profiles``) and ``custom_data`` keys.
    """
    meta = load_metadata(path)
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


def format_bag_info(info: dict[str, Any]) -> str:
    """Human-readable text of a :func:`bag_info` dict.

    With ``info['simulated_span_ns']`` (``(first, last)`` header stamps [ns] of the plant
    states, :func:`bag.simulated_span`) the simulated span is shown beside the wall span (the
    log times: how long the recording took).
    """
    span = info.get('simulated_span_ns')
    duration = f'duration: {info["duration_s"]:.3f} s wall (log time)'
    if span is not None:
        first, last = (value * 1e-9 for value in span)
        duration += f', {last - first:.3f} s simulated (stamps {first:.3f} to {last:.3f} s)'
    lines = [f'storage:  {info["storage"]}', f'files:    {len(info["files"])}',
             f'messages: {info["message_count"]}', duration,
             f'custom:   {", ".join(info["custom_data"]) or "-"}', 'topics:']
    width = max((len(n) for n in info['topics']), default=0)
    for name, topic in info['topics'].items():
        lines.append(f'  {name:<{width}}  {topic["count"]:>8}  {topic["type"]}')
    return '\n'.join(lines)

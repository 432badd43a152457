"""flexlink_msgs_py.bag.io without nodes: round trip, metadata, chunking, repair after a crash."""

import os
from pathlib import Path
import shutil

import pytest

from support.bags import check_with_mcap_reader
import yaml

pytest.importorskip('rclpy')

from rclpy.serialization import serialize_message  # noqa: E402

from flexlink_msgs_py import contract  # noqa: E402
from flexlink_msgs_py.bag import io as bag  # noqa: E402

STEP_NS = 1_000_000
PERIOD_NS = 50_000_000
CUSTOM = {'scenario_file': 'scenarios/contact.yaml', 'scenario_yaml': 'wall: {x: 0.3}\n'}


def _steps(n):
    """``(topic, t_log_ns, raw)`` of ``n`` plant steps on four topics (distinct log times)."""
    out = []
    for k in range(n):
        t = k * STEP_NS
        for i, msg in enumerate((contract.build_joint_states(t, 0.1 * k, 1.0, 2.0),
                                 contract.build_tip_state(t, 0.01 * k, 0.5),
                                 contract.build_controller_state(
                                     t, {f: float(k) for f in contract.CONTROLLER_STATE_FIELDS}),
                                 contract.build_clock(t))):
            name = (contract.JOINT_STATES, contract.TIP_STATE, contract.CONTROLLER_STATE,
                    contract.CLOCK)[i].name
            out.append((name, 10_000 + 10 * len(out), serialize_message(msg)))
    return out


def _write(path, storage, messages, close=True):
    writer = bag.open_writer(path, storage, CUSTOM, split_period_ns=PERIOD_NS)
    for topic, t_ns, data in messages:
        writer.write(topic, t_ns, data)
    if close:
        writer.close()
    return writer


def _by_topic(messages):
    out = {}
    for topic, t_ns, data in messages:
        out.setdefault(topic, []).append((t_ns, data))
    return out


def _raw(path):
    """Messages by contract name; every stored name is fully qualified in the root namespace."""
    stored = list(bag.iter_raw(path))
    assert all(topic == bag.fully_qualified(bag.contract_topic(topic).name)
               for topic, _, _, _ in stored)
    return _by_topic((bag.contract_topic(topic).name, t_ns, data)
                     for topic, _, t_ns, data in stored)


@pytest.mark.parametrize('storage', sorted(bag.STORAGES))
def test_round_trip_metadata_and_chunks(tmp_path, storage):
    messages = _steps(230)
    path = tmp_path / 'run'
    writer = _write(path, storage, messages)
    assert _raw(path) == _by_topic(messages)
    read = bag.read_bag(path)
    assert set(read) == {t.name for t in contract.RECORDED_TOPICS}
    assert [contract.read_joint_states(m)[0] for _, m in read[contract.JOINT_STATES.name]] \
        == [k * STEP_NS for k in range(230)]
    fields = contract.read_controller_state(read[contract.CONTROLLER_STATE.name][7][1])[1]
    assert fields['eta'] == 7.0
    # 230 steps of 1 ms in chunks of 50 ms: 5 files
    assert writer.chunk_count == 5
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == storage
    assert len(meta['relative_file_paths']) == 5 == len(meta['files'])
    assert sum(f['message_count'] for f in meta['files']) == len(messages)
    assert meta['custom_data'] == CUSTOM
    assert bag.bag_custom_data(path) == CUSTOM
    for entry in meta['topics_with_message_count']:
        (qos,) = entry['topic_metadata']['offered_qos_profiles']
        assert qos['reliability'] == contract.QOS_DESCRIPTION['reliability']
        assert qos['durability'] == contract.QOS_DESCRIPTION['durability']
        assert qos['history'] == contract.QOS_DESCRIPTION['history']
        assert qos['depth'] == contract.QOS_DEPTH
        assert entry['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    info = bag.bag_info(path)
    clock = bag.fully_qualified(contract.CLOCK.name)
    assert info['topics'][clock]['count'] == 230
    assert clock in bag.format_bag_info(info)
    # every chunk file is a complete bag file on its own
    for name in meta['relative_file_paths']:
        assert sum(1 for _ in bag.iter_raw(path / name)) > 0


def test_writer_refuses_existing_bag(tmp_path):
    _write(tmp_path / 'run', 'mcap', _steps(2))
    with pytest.raises(FileExistsError):
        bag.open_writer(tmp_path / 'run', 'mcap', CUSTOM)
    with pytest.raises(ValueError, match='storage'):
        bag.open_writer(tmp_path / 'other', 'rosbag1', CUSTOM)


def _crash(path, storage, messages):
    """Write without closing and abandon the writer as a SIGKILL would."""
    writer = _write(path, storage, messages, close=False)
    mcap = writer._writer.storage
    if storage == 'mcap':
        mcap.close_chunk()        # flush the buffered records, then cut the file short
        mcap.bio.flush()
        size = mcap.bio.tell()
        mcap.bio.close()
        os.truncate(mcap.path, size - 40)
    else:
        mcap.conn.close()         # uncommitted: the open chunk's rows are gone
    return writer


@pytest.mark.parametrize('storage', sorted(bag.STORAGES))
@pytest.mark.parametrize('lose_metadata', [False, True])
def test_repair_after_crash(tmp_path, storage, lose_metadata):
    messages = _steps(230)
    path = tmp_path / 'run'
    writer = _crash(path, storage, messages)
    complete = writer.chunk_count
    assert complete == 4
    # metadata.yaml as left by the crash lists exactly the complete chunks and reads
    assert sum(1 for _ in bag.iter_raw(path)) == sum(c['count'] for c in writer._chunks)
    if lose_metadata:
        (path / 'metadata.yaml').unlink()
    before = {p.name: p.stat().st_size for p in path.rglob('*') if p.is_file()
              and p.name != 'metadata.yaml'}
    report = bag.repair_bag(path)
    assert len(report['complete']) == complete
    assert report['damaged']
    assert bag.bag_custom_data(path) == CUSTOM
    got = _raw(path)
    sent = _by_topic(messages)
    boundary = complete * PERIOD_NS
    for topic, items in sent.items():
        received = got.get(topic, [])
        assert received == items[:len(received)]
        # everything before the open chunk survives; at most one chunk period is lost
        assert len(received) >= boundary // STEP_NS
    if storage == 'mcap':
        assert report['salvaged'], report    # most of the truncated chunk was recovered
    # nothing was destroyed: every old file still exists (damaged ones renamed)
    after = {p.name: p.stat().st_size for p in path.rglob('*') if p.is_file()}
    for name, size in before.items():
        kept = name if name in after else f'{name}.damaged'
        assert after[kept] == size, name
    assert report['message_count'] == sum(len(v) for v in got.values())
    # repairing a repaired bag changes nothing
    again = bag.repair_bag(path)
    assert again['message_count'] == report['message_count']
    assert not again['damaged']


def test_repair_complete_bag_without_metadata(tmp_path):
    messages = _steps(120)
    path = tmp_path / 'run'
    _write(path, 'mcap', messages)
    shutil.copy(path / 'metadata.yaml', tmp_path / 'orig.yaml')
    (path / 'metadata.yaml').unlink()
    report = bag.repair_bag(path)
    assert not report['damaged'] and report['message_count'] == len(messages)
    assert _raw(path) == _by_topic(messages)
    assert bag.bag_custom_data(path) == CUSTOM
    assert Path(tmp_path / 'orig.yaml').exists()


def _relative(path, storage, messages, names):
    writer = bag.open_writer(path, storage, CUSTOM, split_period_ns=PERIOD_NS,
                             topic_names=names)
    for topic, t_ns, data in messages:
        writer.write(topic, t_ns, data)
    writer.close()


@pytest.mark.parametrize('namespace', [None, '/', '/arm1', '/a/b'])
def test_readers_match_the_last_name_component(tmp_path, namespace):
    """Old bags (relative names) and new ones (any namespace) read alike."""
    messages = _steps(60)
    names = {t.name: (t.name if namespace is None else bag.fully_qualified(t.name, namespace))
             for t in contract.RECORDED_TOPICS}
    path = tmp_path / 'run'
    _relative(path, 'mcap', messages, names)
    stored = {topic for topic, _, _, _ in bag.iter_raw(path)}
    assert stored == {names[t] for t, _, _ in messages}
    read = bag.read_bag(path)
    assert set(read) == {t.name for t in contract.RECORDED_TOPICS}
    assert [contract.read_joint_states(m)[0] for _, m in read[contract.JOINT_STATES.name]] \
        == [k * STEP_NS for k in range(60)]
    assert set(bag.read_bag(path, names='stored')) == set(names.values())
    assert set(bag.bag_info(path)['topics']) == set(names.values())
    # the writer accepts the stored spelling too
    assert bag.contract_topic('/x/y/joint_states') is contract.JOINT_STATES
    assert bag.contract_topic('/arm1/clock') is contract.CLOCK
    assert bag.contract_topic('/arm1/unknown') is None


def test_independent_mcap_reader(tmp_path):
    messages = _steps(230)
    _write(tmp_path / 'run', 'mcap', messages)
    assert check_with_mcap_reader(tmp_path / 'run') == len(messages)


def test_sqlite3_files_as_rosbag2_writes_them(tmp_path):
    import sqlite3
    messages = _steps(120)
    path = tmp_path / 'run'
    _write(path, 'sqlite3', messages)
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    for name in meta['relative_file_paths']:
        con = sqlite3.connect(f'file:{path / name}?mode=ro', uri=True)
        try:
            assert con.execute('SELECT ros_distro FROM schema').fetchall() == [('jazzy',)]
            (text,) = con.execute('SELECT metadata FROM metadata').fetchone()
            topics = con.execute('SELECT name, type_description_hash FROM topics').fetchall()
        finally:
            con.close()
        embedded = yaml.safe_load(text)
        assert embedded['relative_file_paths'][-1] == name
        assert embedded['ros_distro'] == 'jazzy'
        assert all(n.startswith('/') and h.startswith('RIHS01_') for n, h in topics)


def test_sqlite3_commits_as_it_grows(tmp_path, monkeypatch):
    """Rows of the open chunk are committed every SQLITE_COMMIT_MESSAGES (and on flush)."""
    import sqlite3
    # no flush by wall time while writing (a loaded machine took 0.2 s for the first rows,
    # flushed, and the count of rows since the last commit started again)
    monkeypatch.setattr(bag, 'FLUSH_PERIOD_S', float('inf'))
    messages = _steps(bag.SQLITE_COMMIT_MESSAGES // 2)        # 2 x that many messages
    path = tmp_path / 'run'
    writer = bag.open_writer(path, 'sqlite3', CUSTOM, split_period_ns=0)
    for topic, t_ns, data in messages[:bag.SQLITE_COMMIT_MESSAGES + 10]:
        writer.write(topic, t_ns, data)
    file = writer._writer.storage.path

    def committed():
        con = sqlite3.connect(f'file:{file}?mode=ro', uri=True)
        try:
            return con.execute('SELECT COUNT(*) FROM messages').fetchone()[0]
        finally:
            con.close()

    assert committed() >= bag.SQLITE_COMMIT_MESSAGES
    writer.flush()
    assert committed() == bag.SQLITE_COMMIT_MESSAGES + 10
    writer.close()


def test_playback_clock_plays_stamps_or_log_times():
    from flexlink_msgs_py.bag.io import Pace, PlaybackClock
    clock_msg = lambda t: serialize_message(contract.build_clock(t))  # noqa: E731
    stamped = {'/clock': True, '/other': False}
    simulated = PlaybackClock(stamped)
    # no stamp yet: at once; then the stamps; an unstamped message keeps the newest stamp;
    # a stamp older than the newest does not take the time back
    assert simulated.time_ns('/other', 5, b'\x00' * 16) is None
    assert simulated.time_ns('/clock', 10, clock_msg(2_000_000)) == 2_000_000
    assert simulated.time_ns('/other', 900, b'\x00' * 16) == 2_000_000
    assert simulated.time_ns('/clock', 901, clock_msg(1_000_000)) == 2_000_000
    assert simulated.time_ns('/clock', 1000, clock_msg(7_000_000)) == 7_000_000
    recorded = PlaybackClock(stamped, Pace.RECORDED)
    assert recorded.time_ns('/clock', 1000, clock_msg(7_000_000)) == 1000
    assert bag.is_stamped('sensor_msgs/msg/JointState') and bag.is_stamped(
        'rosgraph_msgs/msg/Clock')
    assert not bag.is_stamped('visualization_msgs/msg/MarkerArray')


def test_bag_info_shows_the_simulated_span_beside_the_wall_span(tmp_path):
    # A graph slower than real time: 5 steps of 1 ms logged 1 s apart.
    path = tmp_path / 'slow'
    with bag.open_writer(path, 'mcap', {}) as writer:
        for k in range(5):
            t = (k + 3) * 1_000_000
            writer.write(contract.JOINT_STATES.name, 1_000_000_000 * (k + 1),
                         serialize_message(contract.build_joint_states(t, 0.0, 0.0, 0.0)))
            writer.write(contract.CLOCK.name, 1_000_000_000 * (k + 1) + 1,
                         serialize_message(contract.build_clock(t)))
    assert bag.simulated_span(path) == (3_000_000, 7_000_000)
    from flexlink_impedance_controller.cli.main import main
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(['bag', 'info', str(path)]) == 0
    assert ('duration: 4.000 s wall (log time), 0.004 s simulated (stamps 0.003 to 0.007 s)'
            in out.getvalue())

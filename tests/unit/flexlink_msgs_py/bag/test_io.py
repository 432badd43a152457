"""flexlink_msgs_py.bag.io without nodes: round trip, chunking, names, the player's clock."""

import pytest

from support.bags import check_with_mcap_reader
from support.bag_steps import (
    by_topic, CUSTOM, PERIOD_NS, raw_by_contract_name, STEP_NS, steps, write_steps)
import yaml

pytest.importorskip('rclpy')

from rclpy.serialization import serialize_message  # noqa: E402

from flexlink_msgs_py import contract  # noqa: E402
from flexlink_msgs_py.bag import io as bag  # noqa: E402


@pytest.mark.parametrize('storage', sorted(bag.STORAGES))
def test_round_trip_metadata_and_chunks(tmp_path, storage):
    messages = steps(230)
    path = tmp_path / 'run'
    writer = write_steps(path, storage, messages)
    assert raw_by_contract_name(path) == by_topic(messages)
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
    write_steps(tmp_path / 'run', 'mcap', steps(2))
    with pytest.raises(FileExistsError):
        bag.open_writer(tmp_path / 'run', 'mcap', CUSTOM)
    with pytest.raises(ValueError, match='storage'):
        bag.open_writer(tmp_path / 'other', 'rosbag1', CUSTOM)


def _relative(path, storage, messages, names):
    writer = bag.open_writer(path, storage, CUSTOM, split_period_ns=PERIOD_NS,
                             topic_names=names)
    for topic, t_ns, data in messages:
        writer.write(topic, t_ns, data)
    writer.close()


@pytest.mark.parametrize('namespace', [None, '/', '/arm1', '/a/b'])
def test_readers_match_the_last_name_component(tmp_path, namespace):
    """Old bags (relative names) and new ones (any namespace) read alike."""
    messages = steps(60)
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
    messages = steps(230)
    write_steps(tmp_path / 'run', 'mcap', messages)
    assert check_with_mcap_reader(tmp_path / 'run') == len(messages)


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

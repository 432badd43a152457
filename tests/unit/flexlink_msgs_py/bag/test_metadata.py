"""flexlink_msgs_py.bag.metadata: names, QoS, metadata.yaml and the bag summary (no rclpy)."""

import struct

import pytest
import yaml

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag.metadata import (
    bag_custom_data, bag_info, bag_metadata, BagError, contract_topic, format_bag_info,
    fully_qualified, load_metadata, message_definition, offered_qos_profiles, recorded_topics,
    stamp_ns, write_metadata)

#: Three chunks by hand: two with messages, an empty one (no time span).
CHUNKS = [
    {'path': 'run_0.mcap', 'start': 10, 'end': 40, 'count': 3,
     'topic_counts': {'/joint_states': 2, '/clock': 1}},
    {'path': 'run_1.mcap', 'start': 50, 'end': 90, 'count': 2,
     'topic_counts': {'/joint_states': 2}},
    {'path': 'run_2.mcap', 'start': 0, 'end': 0, 'count': 0, 'topic_counts': {}},
]


def _topics():
    return {name: entry for name, entry in recorded_topics().items()
            if name in ('/joint_states', '/clock')}


@pytest.mark.parametrize('name, namespace, qualified', [
    ('joint_states', '/', '/joint_states'),
    ('joint_states', '/arm1', '/arm1/joint_states'),
    ('joint_states', '/a/b/', '/a/b/joint_states'),
    ('/clock', '/arm1', '/clock'),
])
def test_names_are_qualified_as_rcl_does(name, namespace, qualified):
    assert fully_qualified(name, namespace) == qualified


def test_a_relative_namespace_is_refused():
    with pytest.raises(ValueError, match="namespace 'arm1' refused: must be absolute"):
        fully_qualified('joint_states', 'arm1')


def test_a_stored_name_stands_for_the_contract_topic_of_its_last_component():
    assert contract_topic('joint_states') is contract.JOINT_STATES
    assert contract_topic('/a/b/tip_state') is contract.TIP_STATE
    assert contract_topic('/joint_states_extra') is None


def test_the_stamp_is_read_in_either_byte_order():
    from rclpy.serialization import serialize_message
    t_ns = 1_234_567_890_123
    assert stamp_ns(serialize_message(contract.build_clock(t_ns))) == t_ns
    # encapsulation header 00 00: big-endian CDR; 00 01: little-endian
    assert stamp_ns(b'\x00\x00\x00\x00' + struct.pack('>iI', 3, 5)) == 3_000_000_005
    assert stamp_ns(b'\x00\x01\x00\x00' + struct.pack('<iI', -1, 7)) == -999_999_993
    assert stamp_ns(b'\x00\x01\x00\x00' + b'\x00' * 7) is None


def test_metadata_by_hand():
    info = bag_metadata('mcap', CHUNKS, _topics(), {'scenario_file': 'a.yaml', 'count': 3})
    assert info['version'] == 9 and info['ros_distro'] == 'jazzy'
    assert info['storage_identifier'] == 'mcap'
    # the empty chunk does not pull the start to 0
    assert info['starting_time'] == {'nanoseconds_since_epoch': 10}
    assert info['duration'] == {'nanoseconds': 80}
    assert info['message_count'] == 5
    counts = {e['topic_metadata']['name']: e['message_count']
              for e in info['topics_with_message_count']}
    assert counts == {'/joint_states': 4, '/clock': 1}
    assert info['relative_file_paths'] == ['run_0.mcap', 'run_1.mcap', 'run_2.mcap']
    assert [f['duration']['nanoseconds'] for f in info['files']] == [30, 40, 0]
    assert info['custom_data'] == {'scenario_file': 'a.yaml', 'count': '3'}  # text only
    assert bag_metadata('sqlite3', [], {}, {})['custom_data'] is None


def test_written_metadata_reads_back_as_the_summary(tmp_path):
    write_metadata(tmp_path, 'sqlite3', CHUNKS, _topics(), {'b': '2', 'a': '1'})
    assert not list(tmp_path.glob('*.tmp'))  # written in place atomically
    assert load_metadata(tmp_path) == bag_metadata('sqlite3', CHUNKS, _topics(),
                                                   {'b': '2', 'a': '1'})
    assert bag_custom_data(tmp_path) == {'a': '1', 'b': '2'}
    info = bag_info(tmp_path)
    assert info['storage'] == 'sqlite3'
    assert info['files'] == ['run_0.mcap', 'run_1.mcap', 'run_2.mcap']
    assert (info['message_count'], info['start_ns']) == (5, 10)
    assert info['duration_s'] == pytest.approx(80e-9)
    assert {name: t['count'] for name, t in info['topics'].items()} == \
        {'/joint_states': 4, '/clock': 1}
    assert info['topics']['/clock']['type'] == contract.CLOCK.msgtype
    assert info['custom_data'] == ['a', 'b']
    text = format_bag_info(info)
    lines = text.splitlines()
    assert lines[:5] == ['storage:  sqlite3', 'files:    3', 'messages: 5',
                         'duration: 0.000 s wall (log time)', 'custom:   a, b']
    assert f'  {"/clock":<13}  {1:>8}  {contract.CLOCK.msgtype}' in lines  # names padded
    spanned = format_bag_info(dict(info, simulated_span_ns=(3_000_000, 7_000_000)))
    assert 'duration: 0.000 s wall (log time), 0.004 s simulated (stamps 0.003 to 0.007 s)' \
        in spanned


def test_bad_metadata_is_a_bag_error_naming_the_file(tmp_path):
    with pytest.raises(BagError, match='metadata.yaml: cannot read bag metadata'):
        load_metadata(tmp_path)
    (tmp_path / 'metadata.yaml').write_text('something: else\n')
    with pytest.raises(BagError, match='not rosbag2 metadata'):
        load_metadata(tmp_path)
    (tmp_path / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'custom_data': {'n': 3}}}))
    with pytest.raises(BagError, match='custom_data must map text to text'):
        bag_custom_data(tmp_path)


def test_recorded_topics_carry_type_hash_and_the_contract_qos():
    topics = recorded_topics({contract.JOINT_STATES.name: '/arm1/joint_states'})
    others = {fully_qualified(t.name) for t in contract.RECORDED_TOPICS
              if t is not contract.JOINT_STATES}
    assert set(topics) == {'/arm1/joint_states'} | others
    msgtype, digest, (qos,) = topics['/arm1/joint_states']
    assert msgtype == contract.JOINT_STATES.msgtype and digest.startswith('RIHS01_')
    assert len(digest) == len('RIHS01_') + 64
    (offered,) = offered_qos_profiles()
    assert qos == offered
    assert offered.depth == contract.QOS_DEPTH
    assert offered.reliability.name.lower() == contract.QOS_DESCRIPTION['reliability']


def test_the_schema_text_is_the_ros2msg_definition_with_its_dependencies():
    text = message_definition('rosgraph_msgs/msg/Clock')
    assert text.startswith('builtin_interfaces/Time clock')
    assert '\nMSG: builtin_interfaces/Time\n' in text
    assert 'int32 sec' in text and 'uint32 nanosec' in text
    assert message_definition('rosgraph_msgs/msg/Clock') is text  # generated once

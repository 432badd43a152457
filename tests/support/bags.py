"""Bags for the tests: a small recorded run written directly, and an independent MCAP reader."""

from pathlib import Path

import yaml
from rclpy.serialization import serialize_message

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag

STEP_NS = 1_000_000
#: The scenario text a :func:`record_bag` bag carries by default: the state of 9 ms is the last.
SCENARIO = 'name: tiny\nduration: 0.009\n'


def record_bag(path, steps, skip=(), resend=(), scenario=SCENARIO):
    """A bag of ``steps`` plant steps (those in ``skip`` left out, ``resend`` twice)."""
    writer = bag.open_writer(path, 'mcap', {'scenario_yaml': scenario})
    log = 0
    for k in range(steps):
        if k in skip:
            continue
        t = k * STEP_NS
        messages = [
            (contract.JOINT_STATES, contract.build_joint_states(t, 0.1 * k, 1.0, 2.0 * k)),
            (contract.MODAL_STATES, contract.build_modal_states(t, [0.01 * k, 0.0],
                                                                [0.0, -0.01 * k])),
            (contract.TIP_STATE, contract.build_tip_state(t, 0.5 * k, 0.25)),
            (contract.CONTACT_WRENCH, contract.build_contact_wrench(t, 3.0 if k > 5 else 0.0)),
            (contract.COMMAND, contract.build_command(t, -1.0 * k)),
            (contract.DESIRED_TIP, contract.build_desired_tip(t, 0.2, 0.0, 0.0)),
            (contract.CONTROLLER_STATE, contract.build_controller_state(
                t, {f: float(k) for f in contract.CONTROLLER_STATE_FIELDS}))]
        if k in resend:
            messages += messages[:4]
        for topic, msg in messages:
            log += 10
            writer.write(topic.name, log, serialize_message(msg))
    events = [{'name': 'switch', 'message': '', 'time_s': '0.006', 'what': 'contact',
               'accepted': 'true', 'reason': 'force'}]
    writer.write(contract.SCENARIO_EVENTS.name, log + 10,
                 serialize_message(contract.build_events(6 * STEP_NS, events, 'scenario')))
    writer.close()
    return path


def check_with_mcap_reader(path, namespace='/'):
    """Read every MCAP file of a bag with the ``mcap`` / ``mcap-ros2-support`` packages.

    Every message decodes, topic names are fully qualified, channels carry
    ``topic_type_hash`` (the hash of metadata.yaml) and ``offered_qos_profiles``, and the
    embedded rosbag2 metadata names the file by its final name and ``jazzy``. Returns the
    number of messages decoded.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    meta = yaml.safe_load((Path(path) / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    hashes = {e['topic_metadata']['name']: e['topic_metadata']['type_description_hash']
              for e in meta['topics_with_message_count']}
    assert meta['ros_distro'] == 'jazzy'
    decoded = 0
    for name in meta['relative_file_paths']:
        with open(Path(path) / name, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for channel in reader.get_summary().channels.values():
                assert channel.topic.startswith('/'), channel.topic
                known = bag.contract_topic(channel.topic)
                assert channel.topic == bag.fully_qualified(known.name, namespace)
                assert channel.metadata['topic_type_hash'] == hashes[channel.topic]
                assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
                assert 'reliability' in channel.metadata['offered_qos_profiles']
            for schema, channel, message, msg in reader.iter_decoded_messages():
                assert schema.name == bag.contract_topic(channel.topic).msgtype
                assert msg is not None
                decoded += 1
            (record,) = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
            embedded = yaml.safe_load(record.metadata['serialized_metadata'])
        assert embedded['relative_file_paths'][-1] == name
        assert embedded['files'][-1]['path'] == name
        assert embedded['ros_distro'] == 'jazzy'
        assert embedded['custom_data'] == meta['custom_data']
    assert decoded == meta['message_count']
    return decoded

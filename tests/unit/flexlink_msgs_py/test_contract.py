"""The topic contract: messages built and read back, with rclpy and through a bag's bytes."""

import math

import pytest

pytest.importorskip('rclpy')

from rclpy.serialization import serialize_message  # noqa: E402

from flexlink_msgs_py import contract  # noqa: E402
from flexlink_msgs_py.bag import io as bag  # noqa: E402

T_NS = 3_000_000_123
STATE = {field: float(i) + 0.5 for i, field in enumerate(contract.CONTROLLER_STATE_FIELDS)}


def _round_trips(msg, topic):
    """The message as built, and as a bag reader decodes its serialized bytes."""
    return msg, bag.deserialize(serialize_message(msg), topic.msgtype)


@pytest.mark.parametrize('build, read, topic, args, expected', [
    (contract.build_joint_states, contract.read_joint_states, contract.JOINT_STATES,
     (0.1, -0.2, 0.3), (T_NS, 0.1, -0.2, 0.3)),
    (contract.build_modal_states, contract.read_modal_states, contract.MODAL_STATES,
     ([1.0, 2.0], [3.0, 4.0]), (T_NS, [1.0, 2.0], [3.0, 4.0])),
    (contract.build_tip_state, contract.read_tip_state, contract.TIP_STATE, (0.16, -0.5),
     (T_NS, 0.16, -0.5)),
    (contract.build_contact_wrench, contract.read_contact_wrench, contract.CONTACT_WRENCH,
     (2.5,), (T_NS, 2.5)),
    (contract.build_command, contract.read_command, contract.COMMAND, (-7.0,), (T_NS, -7.0)),
    (contract.build_desired_tip, contract.read_desired_tip, contract.DESIRED_TIP,
     (0.2, 0.01, -0.3), (T_NS, 0.2, 0.01, -0.3)),
    (contract.build_controller_state, contract.read_controller_state,
     contract.CONTROLLER_STATE, (STATE,), (T_NS, STATE))])
def test_every_built_message_reads_back(build, read, topic, args, expected):
    for msg in _round_trips(build(T_NS, *args), topic):
        assert read(msg) == expected


def test_events_read_back_with_their_level_and_values():
    events = [{'name': 'switch', 'level': 1, 'message': 'to contact', 'time_s': '1.6',
               'what': 'contact', 'accepted': 'true', 'reason': ''}]
    for msg in _round_trips(contract.build_events(T_NS, events, 'scenario'),
                            contract.SCENARIO_EVENTS):
        t_ns, (event,) = contract.read_events(msg)
        assert t_ns == T_NS and event == events[0]


def test_clock_and_time_conversions():
    msg = contract.build_clock(T_NS)
    assert contract.stamp_to_ns(msg.clock) == T_NS
    assert (msg.clock.sec, msg.clock.nanosec) == (3, 123)
    assert contract.seconds_to_ns(T_NS * 1e-9) == T_NS
    assert contract.seconds_to_ns(1e-3) == 1_000_000
    with pytest.raises(contract.ContractError, match='>= 0'):
        contract.ns_to_stamp(-1, msg.clock)


def test_readers_refuse_messages_that_break_the_contract():
    joint = contract.build_joint_states(T_NS, 0.0, 0.0, 0.0)
    joint.name = ['elbow']
    with pytest.raises(contract.ContractError, match="expected name \\['hub'\\]"):
        contract.read_joint_states(joint)
    wrench = contract.build_contact_wrench(T_NS, 1.0)
    wrench.header.frame_id = 'floor'
    with pytest.raises(contract.ContractError, match="expected frame 'wall'"):
        contract.read_contact_wrench(wrench)
    desired = contract.build_desired_tip(T_NS, 0.0, 0.0, 0.0)
    desired.points = []
    with pytest.raises(contract.ContractError, match='one point'):
        contract.read_desired_tip(desired)
    with pytest.raises(contract.ContractError, match='missing fields'):
        contract.build_controller_state(T_NS, {'s': 0.0})
    modal = contract.build_modal_states(T_NS, [1.0], [2.0])
    modal.name = ['mode_2']
    with pytest.raises(contract.ContractError, match='mode_1..mode_N'):
        contract.read_modal_states(modal)


def test_joint_states_without_effort_read_as_nan():
    msg = contract.build_joint_states(T_NS, 0.0, 0.0, 0.0)
    msg.effort = []
    assert math.isnan(contract.read_joint_states(msg)[3])


def test_topic_tables_are_consistent():
    names = [t.name for t in contract.TOPICS]
    assert len(names) == len(set(names))
    assert contract.RECORDER_PROGRESS not in contract.RECORDED_TOPICS
    assert set(contract.STATE_TOPICS) <= set(contract.RECORDED_TOPICS)
    assert all(t.per_step for t in contract.STATE_TOPICS)
    assert contract.mode_names(3) == ['mode_1', 'mode_2', 'mode_3']
    assert contract.QOS_DESCRIPTION['depth'] == contract.QOS_DEPTH
    for topic in contract.TOPICS:
        assert topic.python_class.__name__ == topic.msgtype.rsplit('/', 1)[-1]

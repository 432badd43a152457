"""The Foxglove stream without ROS (foxglove/stream.py): channels, the bounded queue,
simulated time, pacing, the host and port rules."""

import pytest

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag.metadata import fully_qualified
from flexlink_msgs_py.errors import InputError
from flexlink_msgs_py.foxglove.stream import (
    bag_channels, ChannelSpec, check_port, contract_channels, FrameQueue, host_warning, paced,
    SimulatedClock, wall_position)


def test_frame_queue_drops_its_oldest_and_counts():
    queue = FrameQueue(3)
    assert [queue.put(i) for i in range(5)] == [True, True, True, False, False]
    assert queue.take(timeout=0) == [2, 3, 4]
    assert (queue.received, queue.dropped) == (5, 2)
    assert queue.take(timeout=0) == []
    with pytest.raises(ValueError, match='capacity 0 refused'):
        FrameQueue(0)


def _clock(t_ns):
    from rclpy.serialization import serialize_message
    return serialize_message(contract.build_clock(t_ns))


def test_paced_follows_simulated_time_over_rate():
    clock = ChannelSpec('/clock', contract.CLOCK.msgtype)
    marker = ChannelSpec('/beam_marker', contract.BEAM_MARKER.msgtype)
    messages = [(clock, _clock(0)), (marker, b''), (clock, _clock(500_000_000)),
                (clock, _clock(2_000_000_000))]
    now = [100.0]
    slept = []

    def sleep(seconds):
        slept.append(seconds)
        now[0] += seconds
    played = list(paced(messages, rate=2.0, sleep=sleep, monotonic=lambda: now[0]))
    assert played == messages
    assert slept == pytest.approx([0.25, 0.75])  # 0.5 s and 2 s of simulated time at rate 2
    slept.clear()
    assert list(paced(messages, rate=0, sleep=sleep, monotonic=lambda: now[0])) == messages
    assert slept == []
    # start_offset skips simulated time; the pace counts from the first message played
    assert list(paced(messages, rate=1.0, start_offset_s=1.0, sleep=sleep,
                      monotonic=lambda: now[0])) == messages[3:]
    with pytest.raises(ValueError):
        list(paced(messages, rate=-1.0))


def test_only_loopback_is_served_without_a_warning():
    for host in ('127.0.0.1', 'localhost', '::1', '127.0.0.2'):
        assert host_warning(host) is None
    for host in ('0.0.0.0', '192.0.2.1', 'example.org'):
        assert 'no authentication' in host_warning(host)
    with pytest.raises(InputError):
        host_warning('')
    assert check_port(0) == 0
    for port in (-1, 65536, 8765.0, True):
        with pytest.raises(InputError, match='port'):
            check_port(port)


def _markers(*walls):
    """A serialized MarkerArray: a link marker and one wall per ``(y, depth, alpha)``."""
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray
    link = Marker()
    link.ns = 'link'
    markers = [link]
    for y, depth, alpha in walls:
        wall = Marker()
        wall.ns = 'wall'
        wall.pose.position.y, wall.scale.y, wall.color.a = y, depth, alpha
        markers.append(wall)
    return serialize_message(MarkerArray(markers=markers))


def test_the_wall_is_the_face_of_the_wall_marker():
    assert wall_position(_markers((0.35, 0.1, 1.0))) == (pytest.approx(0.30, abs=1e-15), True)
    assert wall_position(_markers((0.2, 0.04, 0.0))) == (pytest.approx(0.18, abs=1e-15), False)
    assert wall_position(_markers()) is None
    assert wall_position(b'\x00\x01\x00\x00\xff') is None


def test_contract_channels_are_qualified_in_the_namespace_or_named():
    recorded = contract.RECORDED_TOPICS
    channels = contract_channels('/arm1')
    assert [c.msgtype for c in channels] == [t.msgtype for t in recorded]
    assert [c.topic for c in channels] == [fully_qualified(t.name, '/arm1') for t in recorded]
    renamed = contract_channels('/', {contract.JOINT_STATES.name: '/remapped/js'})
    by_type_and_name = {(c.msgtype, c.topic) for c in renamed}
    assert (contract.JOINT_STATES.msgtype, '/remapped/js') in by_type_and_name
    assert len(renamed) == len(recorded)


def test_bag_channels_make_old_relative_names_absolute():
    info = {'topics': {'joint_states': {'type': 'sensor_msgs/msg/JointState', 'count': 3},
                       '/arm1/clock': {'type': 'rosgraph_msgs/msg/Clock', 'count': 2}}}
    assert bag_channels(info) == [ChannelSpec('/joint_states', 'sensor_msgs/msg/JointState'),
                                  ChannelSpec('/arm1/clock', 'rosgraph_msgs/msg/Clock')]


def test_a_channel_knows_its_stamp_and_whether_it_is_the_clock():
    joints = ChannelSpec('/joint_states', 'sensor_msgs/msg/JointState')
    clock = ChannelSpec('/arm1/clock', contract.CLOCK.msgtype)
    marker = ChannelSpec('/beam_marker', contract.BEAM_MARKER.msgtype)
    assert joints.schema_text.startswith('std_msgs/Header header')
    assert 'MSG: builtin_interfaces/Time' in joints.schema_text
    assert joints.stamped and clock.stamped and not marker.stamped
    assert clock.is_clock and not joints.is_clock
    assert not ChannelSpec('/arm1/clock', 'std_msgs/msg/String').is_clock


def test_simulated_time_is_the_newest_stamp_and_never_goes_back():
    clock = ChannelSpec('/clock', contract.CLOCK.msgtype)
    marker = ChannelSpec('/beam_marker', contract.BEAM_MARKER.msgtype)
    time = SimulatedClock()
    assert time.stamp(marker, b'') == 0  # nothing seen yet
    assert time.stamp(clock, _clock(3_000_000)) == 3_000_000
    assert time.stamp(marker, _markers()) == 3_000_000  # unstamped: the newest stamp
    assert time.stamp(clock, _clock(1_000_000)) == 1_000_000  # its own stamp ...
    assert time.now_ns == 3_000_000  # ... without taking the time back
    assert time.stamp(clock, b'\x00\x01') == 3_000_000  # too short to hold a stamp

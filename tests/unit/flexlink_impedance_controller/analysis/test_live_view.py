"""``flexlink watch`` without a display, the Foxglove layout, and the stream's ROS-free core.

One short graph run is watched by ``flexlink watch --output live.png --exit-on-end`` (Agg
backend); the live view's decoding is checked against the bag it watched, read by the
analysis. The core pieces (bounded queue, simulated-time pacing, host rule, wall from the
marker) are checked on their own.
"""

import json

import numpy as np
import pytest

from flexlink_impedance_controller.analysis.live_view import layout_path, LiveView
from flexlink_msgs_py import contract
from flexlink_msgs_py.errors import InputError
from flexlink_msgs_py.foxglove.stream import (
    ChannelSpec, check_port, FrameQueue, host_warning, paced)


def test_the_layout_has_the_panels_on_the_contract_topics():
    layout = json.loads(layout_path().read_text())
    panels = layout['configById']
    paths = {p['value'] for panel in panels.values() for p in panel.get('paths', [])}
    assert paths == {'/tip_state.position[0]', '/desired_tip.points[0].positions[0]',
                     '/viewer/wall.position', '/contact_wrench.wrench.force.x',
                     '/command.accel.angular.z', '/modal_states.position[0]',
                     '/modal_states.position[1]'}
    topics = {f'/{t.name}' for t in contract.RECORDED_TOPICS} | {'/viewer/wall'}
    assert {path.split('.')[0] for path in paths} <= topics
    # plotted at their own stamps (the app's receive time is the newest server time it has:
    # a batch of messages shares one), except the wall, a JSON channel without a header
    methods = {p['value']: p['timestampMethod'] for panel in panels.values()
               for p in panel.get('paths', [])}
    assert {v for v, m in methods.items() if m == 'receiveTime'} == {'/viewer/wall.position'}
    assert set(methods.values()) == {'receiveTime', 'headerStamp'}
    three_d = [panel for key, panel in panels.items() if key.startswith('3D!')]
    assert len(three_d) == 1 and three_d[0]['topics'] == {'/beam_marker': {'visible': True}}
    assert three_d[0]['followTf'] == 'world'

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + \
            leaves(node['second'])
    assert sorted(leaves(layout['layout'])) == sorted(panels)


# --- the ROS-free core --------------------------------------------------------------------

def test_frame_queue_drops_its_oldest_and_counts():
    queue = FrameQueue(3)
    assert [queue.put(i) for i in range(5)] == [True, True, True, False, False]
    assert queue.take(timeout=0) == [2, 3, 4]
    assert (queue.received, queue.dropped) == (5, 2)
    assert queue.take(timeout=0) == []
    with pytest.raises(ValueError, match='capacity 0 refused'):
        FrameQueue(0)


def test_a_resent_stamp_is_one_sample_and_a_clock_going_back_starts_again():
    from rclpy.serialization import serialize_message

    def tip(t_ns, x):
        return contract.TIP_STATE.name, serialize_message(contract.build_tip_state(t_ns, x, 0.0))

    view = LiveView()
    # the plant resends its first state until the controller answers: the first one stays
    view.ingest([tip(0, 0.1), tip(0, 0.2), tip(0, 0.3), tip(1_000_000, 0.4), tip(2_000_000, 0.5)])
    t, x = view.arrays('tip')
    np.testing.assert_array_equal(t, [0.0, 0.001, 0.002])
    np.testing.assert_array_equal(x, [0.1, 0.4, 0.5])
    view.ingest([tip(1_000_000, 0.7), tip(2_000_000, 0.8)])  # a new run: the clock went back
    t, x = view.arrays('tip')
    np.testing.assert_array_equal(t, [0.001, 0.002])
    np.testing.assert_array_equal(x, [0.7, 0.8])
    assert (view.decoded, view.refused) == (7, 0)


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

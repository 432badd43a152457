"""``flexlink watch`` without a display, the Foxglove layout, and the stream's ROS-free core.

One short graph run is watched by ``flexlink watch --output live.png --exit-on-end`` (Agg
backend); the live view's decoding is checked against the bag it watched, read by the
analysis. The core pieces (bounded queue, simulated-time pacing, host rule, wall from the
marker) are checked on their own.
"""

import json
import os
from pathlib import Path
import subprocess

import numpy as np
import pytest

from flexlink_impedance_controller.runs.bag_data import run_from_bag
from flexlink_impedance_controller.analysis.live_view import layout_path, LiveView
from flexlink_msgs_py import contract
from flexlink_msgs_py.bag.io import iter_raw
from flexlink_msgs_py.errors import InputError
from flexlink_msgs_py.foxglove.stream import (
    ChannelSpec, check_port, FrameQueue, host_warning, paced)
from support.rosgraph import executable, wait_for

REPO = Path(__file__).resolve().parents[1]


def test_watch_draws_a_running_graph_without_a_display(tmp_path):
    env = dict(os.environ, MPLBACKEND='Agg')
    png = tmp_path / 'live.png'
    watch = subprocess.Popen(
        [executable('flexlink'), 'watch', '--output', str(png), '--exit-on-end', '--rate', '8'],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_for(lambda: png.exists(), 'the first redraw', timeout=60, process=watch)
        run = subprocess.run(
            [executable('flexlink'), 'run', str(REPO / 'scenarios' / 'case_a.yaml'),
             '--duration', '0.4', '--no-analyze', '--processes', '--output',
             str(tmp_path / 'run'), '--domain-id', os.environ['ROS_DOMAIN_ID']],
            cwd=REPO, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
        out, _ = watch.communicate(timeout=60)  # --exit-on-end: it stops by itself
    finally:
        if watch.poll() is None:
            watch.kill()
            watch.wait()
    assert watch.returncode == 0, out
    assert '0 dropped' in out and '0 refused' in out, out
    from matplotlib.image import imread
    image = imread(png)
    assert image.shape[0] > 300 and image.shape[1] > 300
    assert (np.abs(np.diff(image[..., :3], axis=0)) > 0.1).sum() > 1000  # lines drawn
    # The view's decoding of the same bytes is the bag's numbers, as the analysis reads them.
    view = LiveView(window_s=1.0)
    view.ingest((topic, data) for topic, _, _, data in iter_raw(tmp_path / 'run' / 'bag'))
    reference = run_from_bag(tmp_path / 'run' / 'bag')
    t, x = view.arrays('tip')
    np.testing.assert_array_equal(t, reference.t)
    np.testing.assert_array_equal(x, reference.x)
    t, force = view.arrays('force')
    np.testing.assert_array_equal(force, reference.force)
    t, u = view.arrays('u')
    np.testing.assert_array_equal(u, reference.u[np.isfinite(reference.u)])
    assert view.ended and view.refused == 0
    assert view.wall == (pytest.approx(0.16, abs=1e-12), True)
    view.draw()
    view.save(tmp_path / 'again.png')
    assert (tmp_path / 'again.png').stat().st_size > 10_000


def test_watch_refuses_bad_arguments_in_one_line(tmp_path):
    env = dict(os.environ, MPLBACKEND='Agg')
    for arguments, text in [([], 'give --output PNG'), (['--host', '127.0.0.1'], '--host'),
                            (['--namespace', 'arm1', '--output', 'x.png'], 'absolute'),
                            (['--foxglove', '--port', '70000'], 'port 70000 refused'),
                            (['--foxglove', '--host', '192.0.2.1', '--port', '0'],
                             'cannot serve on 192.0.2.1')]:
        result = subprocess.run([executable('flexlink'), 'watch', *arguments], cwd=tmp_path,
                                env=env, capture_output=True, text=True, timeout=60)
        assert result.returncode == 2, (arguments, result.stderr)
        assert text in result.stderr.strip().splitlines()[-1], (arguments, result.stderr)
        assert 'Traceback' not in result.stderr
    # another host than loopback is said out loud before anything is served
    assert 'warning: serving on 192.0.2.1' in result.stderr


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


def test_the_watch_node_refuses_parameters_given_to_it(monkeypatch):
    # It declares none (its options are flexlink watch's): a parameter for it is a mistake,
    # refused as every node refuses an unknown one.
    import rclpy
    from flexlink_impedance_controller.nodes.watch_node import WatchNode
    from flexlink_msgs_py.paramfile import ParameterFileError
    context = rclpy.Context()
    rclpy.init(context=context, args=['flexlink'])
    try:
        monkeypatch.setattr('sys.argv', ['flexlink', '--ros-args', '-p', 'window:=3.0'])
        with pytest.raises(ParameterFileError, match="unknown parameter 'window' of "
                                                     'flexlink_watch'):
            WatchNode(context=context)
        monkeypatch.setattr('sys.argv', ['flexlink', 'watch'])
        WatchNode(context=context).destroy_node()
    finally:
        rclpy.try_shutdown(context=context)

"""``flexlink watch`` without a display, the Foxglove layout, and the stream's ROS-free core.

One short graph run is watched by ``flexlink watch --output live.png --exit-on-end`` (Agg
backend); the live view's decoding is checked against the bag it watched, read by the
analysis. The core pieces (bounded queue, simulated-time pacing, host rule, wall from the
marker) are checked on their own.
"""

import os
from pathlib import Path
import subprocess

import numpy as np
import pytest

from flexlink_impedance_controller.runs.bag_data import run_from_bag
from flexlink_impedance_controller.analysis.live_view import LiveView
from flexlink_msgs_py.bag.io import iter_raw
from support.rosgraph import executable, wait_for

REPO = Path(__file__).resolve().parents[2]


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


def test_watch_ends_when_the_graph_leaves_without_its_end_event(tmp_path):
    """A graph that stops without the scenario's end event reaching the watch (a fault, or a
    watch starved of CPU when the last writer left) ends ``--exit-on-end`` too, once every
    publisher of the watched topics is gone; before the first one came it waits."""
    from support.rosgraph import RosGraph
    from flexlink_msgs_py import contract
    from flexlink_msgs_py.ros.qos import qos_profile
    env = dict(os.environ, MPLBACKEND='Agg')
    png = tmp_path / 'live.png'
    graph = RosGraph('watch_leaving_graph')
    watch = subprocess.Popen(
        [executable('flexlink'), 'watch', '--output', str(png), '--exit-on-end', '--rate', '8'],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_for(lambda: png.exists(), 'the first redraw', timeout=60, process=watch)
        graph.spin_until(lambda: False, timeout=1.0)
        assert watch.poll() is None  # no graph yet: it waits for one
        publisher = graph.node.create_publisher(contract.TIP_STATE.python_class,
                                                contract.TIP_STATE.name, qos_profile())
        graph.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=60)
        for k in range(20):
            publisher.publish(contract.build_tip_state(k * 1_000_000, 0.001 * k, 0.0))
        graph.spin_until(lambda: False, timeout=1.0)
        assert watch.poll() is None  # a graph without its end event: still watching
        graph.node.destroy_publisher(publisher)
        out, _ = watch.communicate(timeout=60)
    finally:
        if watch.poll() is None:
            watch.kill()
            watch.wait()
        graph.close()
    assert watch.returncode == 0, out
    assert 'the graph left without its end event reaching the watch' in out, out
    assert '20 messages drawn, 0 dropped' in out, out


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


# --- the ROS-free core --------------------------------------------------------------------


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

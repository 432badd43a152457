"""The bag recorder node as a subprocess: clean stop on SIGINT / SIGTERM, repair after SIGKILL."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.serialization import serialize_message  # noqa: E402

from flexlink_msgs_py import contract  # noqa: E402
from flexlink_msgs_py.bag import io as bag  # noqa: E402
from flexlink_msgs_py.nodes import recorder_node  # noqa: E402
from flexlink_msgs_py.ros.qos import qos_profile  # noqa: E402

STEP_NS = 1_000_000
WAIT_S = 60.0


def _env():
    """The session's environment (its ROS domain, tests/conftest.py) with this package."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(Path(sys.modules['flexlink_msgs_py'].__file__).parents[1])]
        + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    return env


@pytest.fixture(scope='module')
def node():
    from support.rosgraph import RosGraph
    graph = RosGraph('recorder_test')
    graph.node.executor_ = graph.executor
    yield graph.node
    graph.close()


def _messages(k):
    """Serialized message of every recorded topic for step ``k``."""
    from visualization_msgs.msg import Marker, MarkerArray
    t = k * STEP_NS
    marker = MarkerArray(markers=[Marker(id=k)])
    events = [{'name': 'switch', 'level': 0, 'message': f'step {k}', 'time_s': str(t * 1e-9)}]
    built = {
        contract.JOINT_STATES.name: contract.build_joint_states(t, 0.1 * k, 1.0, 2.0),
        contract.MODAL_STATES.name: contract.build_modal_states(t, [k, 1.0], [2.0, 3.0]),
        contract.TIP_STATE.name: contract.build_tip_state(t, 0.01 * k, 0.5),
        contract.CONTACT_WRENCH.name: contract.build_contact_wrench(t, 1.5),
        contract.COMMAND.name: contract.build_command(t, -0.5 * k),
        contract.DESIRED_TIP.name: contract.build_desired_tip(t, 0.2, 0.0, 0.0),
        contract.CONTROLLER_STATE.name: contract.build_controller_state(
            t, {f: float(k) for f in contract.CONTROLLER_STATE_FIELDS}),
        contract.SCENARIO_EVENTS.name: contract.build_events(t, events, 'test'),
        contract.PLANT_FAULTS.name: contract.build_events(t, events, 'test'),
        contract.BEAM_MARKER.name: marker,
        contract.CLOCK.name: contract.build_clock(t),
    }
    assert set(built) == {topic.name for topic in contract.RECORDED_TOPICS}
    return {name: serialize_message(msg) for name, msg in built.items()}


def _start(tmp_path, *params, namespace='/', stderr=None):
    out = tmp_path / 'bag'
    cmd = [sys.executable, '-m', 'flexlink_msgs_py.nodes.recorder_node', '--ros-args',
           '-p', f'output:={out}', '-r', f'__ns:={namespace}']
    for param in params:
        cmd += ['-p', param]
    proc = subprocess.Popen(cmd, env=_env(), stderr=stderr)
    return proc, out


def _spin_until(node, predicate, timeout=WAIT_S):
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        node.executor_.spin_once(timeout_sec=0.05)
    return predicate()


def _record(node, n_steps, proc, namespace='/', interrupt_at=None):
    """Publish ``n_steps`` messages on every topic; wait until the recorder reports them.

    The topics are published in ``namespace`` (where the recorder runs). With
    ``interrupt_at``, SIGINT goes to the recorder right after step ``interrupt_at`` is
    published and the function returns what was sent, without waiting.
    """
    qos = qos_profile()
    pubs = {t.name: node.create_publisher(t.python_class, bag.fully_qualified(t.name, namespace),
                                          qos)
            for t in contract.RECORDED_TOPICS}
    progress = []
    sub = node.create_subscription(contract.RECORDER_PROGRESS.python_class,
                                   bag.fully_qualified(contract.RECORDER_PROGRESS.name,
                                                       namespace),
                                   lambda msg: progress.append(msg), qos)
    try:
        # the recorder announces it is ready (its subscriptions matched our publishers) with
        # a first recorder_progress, as the plant's flow control expects
        assert _spin_until(node, lambda: proc.poll() is None and all(
            p.get_subscription_count() >= 1 for p in pubs.values())
            and sub.get_publisher_count() >= 1 and progress), 'recorder did not come up'
        sent = {name: [] for name in pubs}
        for k in range(n_steps):
            for name, data in _messages(k).items():
                pubs[name].publish(data)
                sent[name].append(data)
            if k == interrupt_at:
                proc.send_signal(signal.SIGINT)
                return sent
            if k % 20 == 0:
                node.executor_.spin_once(timeout_sec=0)
        total = n_steps * len(pubs)
        _spin_until(node, lambda: progress and int(progress[-1].frame_id) >= total)
        assert progress and int(progress[-1].frame_id) == total
        assert contract.stamp_to_ns(progress[-1].stamp) == (n_steps - 1) * STEP_NS
        return sent
    finally:
        node.destroy_subscription(sub)
        for pub in pubs.values():
            node.destroy_publisher(pub)


def _same(received, sent):
    """Byte-identical except for the zero padding DDS adds to a multiple of 4 bytes."""
    pad = received[len(sent):]
    return received[:len(sent)] == sent and len(pad) < 4 and not any(pad)


def _same_lists(received, sent):
    return len(received) == len(sent) and all(map(_same, received, sent))


def _raw(out, namespace='/'):
    """Serialized messages of a bag by contract name; checks the stored names are qualified."""
    raw = {}
    for topic, _, _, data in bag.iter_raw(out):
        name = bag.contract_topic(topic).name
        assert topic == bag.fully_qualified(name, namespace), topic
        raw.setdefault(name, []).append(data)
    return raw


def _kill(proc):
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=30)


@pytest.mark.parametrize('sig, storage', [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'sqlite3')])
def test_clean_stop_keeps_everything(node, tmp_path, sig, storage):
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text('duration: 1.0\n')
    proc, out = _start(tmp_path, f'storage:={storage}', f'scenario_file:={scenario}',
                       'split.period:=0.1')
    try:
        n_steps = 300
        sent = _record(node, n_steps, proc)
        proc.send_signal(sig)
        assert proc.wait(timeout=WAIT_S) == 0
        raw = _raw(out)
        assert set(raw) == set(sent)
        for name in sent:
            assert _same_lists(raw[name], sent[name]), name
        info = bag.bag_info(out)
        assert info['storage'] == storage
        assert len(info['files']) >= 3
        assert bag.bag_custom_data(out) == {'scenario_file': str(scenario),
                                            'scenario_yaml': 'duration: 1.0\n'}
        assert len(bag.read_bag(out)[contract.JOINT_STATES.name]) == n_steps
    finally:
        _kill(proc)


def test_drained_batches_keep_the_order_of_arrival(node, tmp_path):
    """The recorder writes in batches (one drain every 50 ms here, hundreds of messages of
    every topic each), yet each topic's messages are stored in the order they were published
    and, across topics, in the order they arrived, with log times (their DDS receive times)
    that never decrease. (DDS orders each topic; a reader may see two topics
    of one publisher in another order when it falls behind, and the bag keeps that order.)"""
    proc, out = _start(tmp_path, 'drain_period:=0.05', 'split.period:=0.1')
    try:
        n_steps = 200
        sent = _record(node, n_steps, proc)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=WAIT_S) == 0
    finally:
        _kill(proc)
    stored = [(bag.contract_topic(topic).name, t_ns, data)
              for topic, _, t_ns, data in bag.iter_raw(out)]
    assert len(stored) == n_steps * len(sent)
    for name, messages in sent.items():
        assert _same_lists([data for topic, _, data in stored if topic == name], messages), name
    log_times = [t_ns for _, t_ns, _ in stored]
    assert log_times == sorted(log_times)
    # The log times are each message's own receive time, not one time per drain (with which
    # one topic after the other per batch would pass the check above): nearly all distinct.
    # So the order is the order of arrival, interleaved as DDS delivered it (how much
    # depends on the load: more than 80 % of the messages follow one of another topic on an
    # idle machine, 70 % was seen under the test suite's two workers).
    assert len(set(log_times)) > 0.9 * len(log_times)


def test_a_message_received_during_a_drain_waits_for_the_next_one(node, tmp_path,
                                                                  monkeypatch):
    """The drain takes the topics one after the other: a message of the first topic that
    arrives while the second is taken is left for the next drain, while one of the second
    topic received after it is taken now. The drain holds what was received after it started,
    so the bag's log times still never go back (a recorder under load wrote them 20-60 us
    out of order)."""
    from rclpy.parameter import Parameter
    recorder = recorder_node.RecorderNode(
        context=node.context, parameter_overrides=[
            Parameter('output', value=str(tmp_path / 'bag')),
            Parameter('drain_period', value=0.1)])
    first, second = (name for name, _ in recorder._recorded[:2])
    data = _messages(1)
    calls = []
    waiting = {}

    def take_waiting(subscription):
        name = next(n for n, sub in recorder._recorded if sub is subscription)
        calls.append(name)
        if name == first and len(calls) == 1:  # first drain, first topic: nothing yet
            waiting['started'] = time.time_ns()
        elif name == second and 'late' not in waiting:
            # First drain, second topic: a message of the first topic arrives now, after
            # that topic was taken; this one came after it.
            waiting['late'] = waiting['started'] + 1
            return [(data[second], {'received_timestamp': waiting['started'] + 2})]
        elif name == first and 'late' in waiting and 'taken' not in waiting:
            waiting['taken'] = True
            return [(data[first], {'received_timestamp': waiting['late']})]
        return []

    monkeypatch.setattr(recorder_node, 'take_waiting', take_waiting)
    try:
        recorder.drain()  # takes the second topic's message, received after it started
        assert recorder.writer.message_count == 0
        recorder.drain()
        assert recorder.writer.message_count == 2
    finally:
        recorder.close_bag()
        recorder.destroy_node()
    stored = [(bag.contract_topic(topic).name, t_ns) for topic, _, t_ns, _ in bag.iter_raw(
        tmp_path / 'bag')]
    assert stored == [(first, waiting['started'] + 1), (second, waiting['started'] + 2)]


def test_the_last_drain_writes_what_is_held(node, tmp_path, monkeypatch):
    """A message held by a drain (received after it started) is written when the bag closes,
    even when no drain comes after."""
    from rclpy.parameter import Parameter
    recorder = recorder_node.RecorderNode(
        context=node.context, parameter_overrides=[
            Parameter('output', value=str(tmp_path / 'bag')),
            Parameter('drain_period', value=0.1)])
    name = recorder._recorded[0][0]
    later = time.time_ns() + 10**9  # received "after" the drain started
    monkeypatch.setattr(recorder_node, 'take_waiting', lambda subscription: (
        [(_messages(1)[name], {'received_timestamp': later})]
        if subscription is recorder._recorded[0][1] else []))
    try:
        recorder.drain()
        assert recorder.writer.message_count == 0
        monkeypatch.setattr(recorder_node, 'take_waiting', lambda subscription: [])
        recorder.close_bag()
    finally:
        recorder.destroy_node()
    assert [(bag.contract_topic(topic).name, t_ns) for topic, _, t_ns, _ in bag.iter_raw(
        tmp_path / 'bag')] == [(name, later)]


def _nice_of_threads(pid):
    """The nice value of every thread of a process (``/proc/<pid>/task/*/stat`` field 19)."""
    values = []
    for task in Path(f'/proc/{pid}/task').iterdir():
        stat = (task / 'stat').read_text()
        values.append(int(stat[stat.rindex(')') + 2:].split()[16]))
    return values


@pytest.mark.parametrize('increment', [None, 0])
def test_recorder_process_lowers_the_priority_of_all_its_threads(node, tmp_path, increment):
    own = os.getpriority(os.PRIO_PROCESS, 0)
    proc, out = _start(tmp_path, *([] if increment is None else [f'nice:={increment}']))
    try:
        _record(node, 5, proc)  # up and recording
        expected = own + (recorder_node.NICE if increment is None else increment)
        threads = _nice_of_threads(proc.pid)
        assert len(threads) > 3 and set(threads) == {min(expected, 19)}, threads
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=WAIT_S)
        _kill(proc)


def test_refused_drain_period_ends_the_recorder_at_start(tmp_path):
    log = tmp_path / 'stderr.txt'
    with open(log, 'wb') as stderr:
        proc, out = _start(tmp_path, 'drain_period:=0.0', stderr=stderr)
        try:
            assert proc.wait(timeout=WAIT_S) == 2
        finally:
            _kill(proc)
    text = log.read_text()
    assert 'drain_period 0.0 refused' in text and 'Traceback' not in text, text
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize('storage', sorted(bag.STORAGES))
def test_sigkill_then_repair(node, tmp_path, storage):
    period = 0.1
    proc, out = _start(tmp_path, f'split.period:={period}', f'storage:={storage}')
    try:
        n_steps = 500
        sent = _record(node, n_steps, proc)
        # The recorder flushes the open file every FLUSH_PERIOD_S of wall time: killed after
        # that, it loses nothing (killed at once, it may lose the open file's last 0.2 s).
        time.sleep(3 * bag.FLUSH_PERIOD_S)
        proc.kill()
        proc.wait(timeout=WAIT_S)
    finally:
        _kill(proc)
    report = bag.repair_bag(out)
    assert report['complete']
    raw = _raw(out)
    last = (n_steps - 1) * STEP_NS
    for name, messages in sent.items():
        got = raw.get(name, [])
        # what was recovered is an exact prefix of what was sent (byte-identical, in order)
        assert _same_lists(got, messages[:len(got)]), name
        # at most the open chunk is lost: every missing step lies in the last period
        lost_steps = range(len(got), n_steps)
        assert all(k * STEP_NS >= last - 2 * contract.seconds_to_ns(period)
                   for k in lost_steps), (name, len(got))
    assert report['message_count'] == sum(len(v) for v in raw.values())
    lost = sum(len(v) for v in sent.values()) - report['message_count']
    assert lost == 0, report  # flushed (MCAP) or committed (sqlite3) before the kill
    if storage == 'mcap':
        assert report['salvaged'], report  # the open file, read back record by record


def test_player_republishes_bag(node, tmp_path):
    path = tmp_path / 'played'
    n_steps = 100
    written = {t.name: [] for t in contract.RECORDED_TOPICS}
    with bag.open_writer(path, 'mcap', {}, split_period_ns=30 * STEP_NS) as writer:
        for k in range(n_steps):
            for i, (name, data) in enumerate(_messages(k).items()):
                writer.write(name, 1_000_000 + k * 100_000 + i, data)
                written[name].append(data)
    received = {t.name: [] for t in contract.RECORDED_TOPICS}
    subs = [node.create_subscription(t.python_class, t.name,
                                     lambda msg, n=t.name: received[n].append(msg),
                                     qos_profile(), raw=True)
            for t in contract.RECORDED_TOPICS]
    proc = subprocess.Popen([
        sys.executable, '-m', 'flexlink_msgs_py.nodes.player_node', '--ros-args',
        '-p', f'bag:={path}', '-p', 'rate:=0.0',
        '-p', 'wait_for_subscribers:=30.0'], env=_env())
    try:
        # wait until the player's publishers matched every subscription of ours, then for data
        _spin_until(node, lambda: all(s.get_publisher_count() >= 1 for s in subs)
                    or proc.poll() is not None)
        _spin_until(node, lambda: all(len(v) == n_steps for v in received.values()))
        assert proc.wait(timeout=WAIT_S) == 0
        for name, data in received.items():
            assert _same_lists(data, written[name]), name
    finally:
        _kill(proc)
        for sub in subs:
            node.destroy_subscription(sub)


@pytest.mark.parametrize('namespace', ['/', '/arm1'])
def test_recorded_names_hashes_and_independent_reader(node, tmp_path, namespace):
    """Stored names are the resolved ones; hashes are those the publishers announce."""
    from support.bags import check_with_mcap_reader
    proc, out = _start(tmp_path, 'split.period:=0.05', namespace=namespace)
    try:
        n_steps = 120
        sent = _record(node, n_steps, proc, namespace)
        announced = {}
        for topic in contract.RECORDED_TOPICS:
            name = bag.fully_qualified(topic.name, namespace)
            # the type hash the recorder's own subscription announces (rmw graph)
            # (earlier recorders of this module may linger in the graph cache: same type)
            (announced[name],) = {str(i.topic_type_hash)
                                  for i in node.get_subscriptions_info_by_topic(name)
                                  if i.node_name == 'bag_recorder'}
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=WAIT_S) == 0
    finally:
        _kill(proc)
    raw = _raw(out, namespace)
    for name in sent:
        assert _same_lists(raw[name], sent[name]), name
    hashes = {t: v['type_description_hash'] for t, v in _metadata_topics(out).items()}
    assert hashes == announced
    assert check_with_mcap_reader(out, namespace) == n_steps * len(sent)
    assert len(bag.read_bag(out)[contract.JOINT_STATES.name]) == n_steps


def _metadata_topics(out):
    import yaml
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {e['topic_metadata']['name']: e['topic_metadata']
            for e in meta['topics_with_message_count']}


@pytest.mark.parametrize('storage', sorted(bag.STORAGES))
def test_sigint_while_recording(node, tmp_path, storage):
    """SIGINT in the middle of a stream: exit 0, a closed bag (no open chunk), no traceback."""
    log = tmp_path / 'stderr.txt'
    with open(log, 'wb') as stderr:
        proc, out = _start(tmp_path, f'storage:={storage}', 'split.period:=0.05',
                           stderr=stderr)
        try:
            sent = _record(node, 400, proc, interrupt_at=200)
            assert proc.wait(timeout=WAIT_S) == 0
        finally:
            _kill(proc)
    assert 'Traceback' not in log.read_text(), log.read_text()
    assert not [p for p in out.iterdir() if p.is_dir()], list(out.iterdir())
    raw = _raw(out)
    info = bag.bag_info(out)
    assert info['message_count'] == sum(len(v) for v in raw.values()) > 0
    for name, data in raw.items():
        # what the recorder took before the signal is a prefix of what was sent
        assert _same_lists(data, sent[name][:len(data)]), name


def _bag_to_play(path, n_steps, spacing_ns):
    with bag.open_writer(path, 'mcap', {}, split_period_ns=30 * STEP_NS) as writer:
        for k in range(n_steps):
            for i, (name, data) in enumerate(_messages(k).items()):
                writer.write(name, 1_000_000 + k * spacing_ns + i, data)


def _get_parameter(node, name, timeout=WAIT_S):
    from rcl_interfaces.srv import GetParameters
    from support.rosgraph import call_service
    response = call_service(node, lambda done, wait: _spin_until(node, done, wait),
                            GetParameters, '/bag_player/get_parameters',
                            GetParameters.Request(names=[name]), timeout)
    return response.values[0]


@pytest.mark.parametrize('when', ['waiting', 'playing'])
def test_player_answers_while_playing_and_stops_on_sigint(node, tmp_path, when):
    """Playback does not block the executor; SIGINT at any moment: exit 0, no traceback."""
    path = tmp_path / 'played'
    # 200 steps recorded 0.1 s apart: 20 s of playback at rate 1 at the recorded pace, far
    # longer than the test needs
    _bag_to_play(path, 200, 100_000_000)
    received = []
    sub = node.create_subscription(contract.JOINT_STATES.python_class,
                                   contract.JOINT_STATES.name, received.append, qos_profile(),
                                   raw=True)
    wait = '60.0' if when == 'waiting' else '0.0'
    log = tmp_path / 'stderr.txt'
    with open(log, 'wb') as stderr:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'flexlink_msgs_py.nodes.player_node', '--ros-args',
             '-p', f'bag:={path}', '-p', 'rate:=1.0', '-p', 'pace:=recorded',
             '-p', f'wait_for_subscribers:={wait}'],
            env=_env(), stderr=stderr)
        try:
            if when == 'playing':
                assert _spin_until(node, lambda: len(received) >= 3), 'nothing played'
            value = _get_parameter(node, 'rate')
            assert value.double_value == 1.0
            if when == 'playing':
                assert len(received) < 200      # answered while the bag was playing
            else:
                assert not received             # answered while waiting for subscribers
            assert proc.poll() is None
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=WAIT_S) == 0
        finally:
            _kill(proc)
            node.destroy_subscription(sub)
    text = log.read_text()
    assert 'Traceback' not in text and 'RCLError' not in text, text


def test_player_at_rate_1_plays_simulated_time_not_the_recording_pace(node, tmp_path):
    # 100 steps of 1 ms recorded 1 s apart (a graph 1000 times slower than real time): 0.1 s
    # of simulated time, 100 s at the recorded pace; played in simulated time by default.
    path = tmp_path / 'slow'
    _bag_to_play(path, 100, 1_000_000_000)
    received = []
    # A subscription to every topic of the bag: the player's wait for its subscribers ends
    # once they are all matched (with joint_states alone it would wait the whole 30 s).
    subs = [node.create_subscription(
        t.python_class, t.name,
        received.append if t.name == contract.JOINT_STATES.name else (lambda msg: None),
        qos_profile(), raw=True) for t in contract.RECORDED_TOPICS]
    proc = subprocess.Popen([
        sys.executable, '-m', 'flexlink_msgs_py.nodes.player_node', '--ros-args',
        '-p', f'bag:={path}', '-p', 'rate:=1.0',
        '-p', 'wait_for_subscribers:=30.0'], env=_env())
    try:
        _spin_until(node, lambda: len(received) == 100 or proc.poll() is not None)
        assert proc.wait(timeout=WAIT_S) == 0  # 100 s at the recorded pace: the wait ends
        assert len(received) == 100
    finally:
        _kill(proc)
        for sub in subs:
            node.destroy_subscription(sub)


def test_player_refuses_an_unknown_pace(tmp_path):
    path = tmp_path / 'played'
    _bag_to_play(path, 2, 1_000_000)
    result = subprocess.run([
        sys.executable, '-m', 'flexlink_msgs_py.nodes.player_node', '--ros-args',
        '-p', f'bag:={path}', '-p', 'pace:=wall'], env=_env(),
                            capture_output=True, text=True, timeout=WAIT_S)
    assert result.returncode == 2
    assert "pace 'wall' refused" in result.stderr and 'simulated, recorded' in result.stderr

"""Fault: ``bag_recorder`` stopped by a signal at a random instant while data streams in.

A test node publishes every per-step contract topic (built with ``contract.build_*``, stamps
increasing by one step) as fast as the recorder keeps up (it stays within a window of the
recorder's progress, as the plant's flow control does, so nothing is dropped by the QoS
depth). At instants drawn from a seeded ``random.Random``:

* SIGINT or SIGTERM: the recorder exits 0 and leaves a complete bag (metadata lists every
  file, no open chunk left), readable, whose messages are per topic an exact prefix of what
  was sent (deserialised stamps and values compared);
* SIGKILL: ``flexlink bag repair`` exits 0 and the repaired bag is readable and a prefix of
  what was sent, missing at most the data of the open chunk (one ``split.period``) of the
  topic furthest on (``recorder_progress`` is its newest stamp).
"""

import random
import signal
import subprocess
import time

import pytest

from rclpy.serialization import serialize_message

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag
from flexlink_msgs_py.ros.qos import qos_profile

from support.rosgraph import executable, RosGraph

SEED = 20240606
STEP_NS = 1_000_000
PERIOD = 0.2  # split.period [s of simulated time]
WINDOW = 300  # steps the test may run ahead of the recorder's progress
TOPICS = [t for t in contract.RECORDED_TOPICS if t.per_step] + [contract.SCENARIO_EVENTS]
EVENTS_EVERY = 25  # steps between two scenario_events messages

_rng = random.Random(SEED)
CLEAN = [(sig.name, round(_rng.uniform(0.4, 2.0), 3)) for sig in
         (signal.SIGINT, signal.SIGTERM, signal.SIGINT)]
KILL = [round(_rng.uniform(0.4, 2.0), 3) for _ in range(2)]


def build(topic, k):
    """The message of ``topic`` for step ``k`` (None when the topic has none at k)."""
    t = k * STEP_NS
    if topic is contract.JOINT_STATES:
        return contract.build_joint_states(t, 0.001 * k, 0.5 - 1e-4 * k, 0.25 * k)
    if topic is contract.MODAL_STATES:
        return contract.build_modal_states(t, [1e-5 * k, -2e-5 * k], [0.1, 0.3 * k])
    if topic is contract.TIP_STATE:
        return contract.build_tip_state(t, 0.08 + 1e-5 * k, 0.05)
    if topic is contract.CONTACT_WRENCH:
        return contract.build_contact_wrench(t, 0.01 * (k % 7))
    if topic is contract.COMMAND:
        return contract.build_command(t, -0.5 * k)
    if topic is contract.DESIRED_TIP:
        return contract.build_desired_tip(t, 0.08 + 5e-5 * k, 0.05, 0.0)
    if topic is contract.CONTROLLER_STATE:
        return contract.build_controller_state(
            t, {f: float(i + k) for i, f in enumerate(contract.CONTROLLER_STATE_FIELDS)})
    if topic is contract.CLOCK:
        return contract.build_clock(t)
    if topic is contract.SCENARIO_EVENTS and k % EVENTS_EVERY == 0:
        return contract.build_events(t, [{'name': 'tick', 'level': 0, 'message': f'step {k}',
                                          'time_s': f'{t * 1e-9:.9f}'}], 'test')
    return None


@pytest.fixture
def graph():
    graph = RosGraph('signal_publisher')
    yield graph
    graph.close()


def stream_until(graph, process, stop_after):
    """Publish steps until ``stop_after`` wall seconds have passed; return what was sent.

    Returns
    -------
    sent : dict
        Topic name -> list of the serialized messages sent, in order.
    written_ns : int
        Newest stamp the recorder said it had written (``recorder_progress``) by then.
    """
    qos = qos_profile()
    publishers = {t.name: graph.node.create_publisher(t.python_class, t.name, qos)
                  for t in TOPICS}
    progress = {'ns': -1, 'seen': False}

    def on_progress(msg):
        progress['seen'] = True
        progress['ns'] = max(progress['ns'], contract.stamp_to_ns(msg.stamp))

    graph.node.create_subscription(contract.RECORDER_PROGRESS.python_class,
                                   contract.RECORDER_PROGRESS.name, on_progress, qos)
    # The recorder announces itself ready once it has matched a publisher of every topic.
    assert graph.spin_until(lambda: progress['seen'] and all(
        p.get_subscription_count() >= 1 for p in publishers.values()), 60) \
        and process.poll() is None, 'recorder did not come up'
    sent = {name: [] for name in publishers}
    started = time.monotonic()
    k = 0
    while time.monotonic() - started < stop_after:
        if (k - WINDOW) * STEP_NS > progress['ns']:
            graph.executor.spin_once(timeout_sec=0.01)  # flow control
            continue
        for topic in TOPICS:
            msg = build(topic, k)
            if msg is not None:
                data = serialize_message(msg)
                publishers[topic.name].publish(data)
                sent[topic.name].append(data)
        k += 1
        if k % 10 == 0:
            graph.executor.spin_once(timeout_sec=0)
    return sent, progress['ns']


def start_recorder(graph, out):
    return graph.start('bag_recorder', '-p', f'output:={out}', '-p',
                       f'split.period:={PERIOD}', log=out.parent / 'recorder.log')


def assert_prefix(out, sent):
    """Check the bag is readable and a per-topic prefix of ``sent``; return the kept counts."""
    topics = bag.read_bag(out)
    kept = {}
    for topic in TOPICS:
        got = [bag.to_plain(m) for _, m in topics.get(topic.name, [])]
        expected = [bag.to_plain(bag.deserialize(data, topic.msgtype)) for data in
                    sent[topic.name][:len(got)]]
        assert got == expected, topic.name
        kept[topic.name] = len(got)
    return kept


def assert_complete(out, repaired=False):
    """Metadata lists every storage file and no open chunk is left; return the info.

    ``flexlink bag repair`` never deletes recorded data: it keeps what it could not read of
    the open chunk as ``*.damaged`` (no storage file, so not listed in the metadata).
    """
    info = bag.bag_info(out)
    files = sorted(p.name for p in out.iterdir() if p.suffix in ('.mcap', '.db3'))
    assert sorted(info['files']) == files and files
    assert not [p for p in out.glob('_open_chunk_*') if p.is_dir()], 'an open chunk is left'
    damaged = list(out.glob('*.damaged'))
    assert repaired or not damaged, damaged
    return info


@pytest.mark.parametrize('sig, after', CLEAN)
def test_clean_stop_at_a_random_instant_leaves_a_complete_prefix(graph, tmp_path, sig, after):
    out = tmp_path / 'bag'
    process = start_recorder(graph, out)
    sent, _ = stream_until(graph, process, after)
    process.send_signal(getattr(signal, sig))
    assert process.wait(timeout=60) == 0
    info = assert_complete(out)
    kept = assert_prefix(out, sent)
    assert info['message_count'] == sum(kept.values())
    assert kept[contract.JOINT_STATES.name] > 0


@pytest.mark.parametrize('after', KILL)
def test_sigkill_at_a_random_instant_then_repair(graph, tmp_path, after):
    out = tmp_path / 'bag'
    process = start_recorder(graph, out)
    sent, written_ns = stream_until(graph, process, after)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=60)
    result = subprocess.run([executable('flexlink'), 'bag', 'repair', str(out)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert_complete(out, repaired=True)
    kept = assert_prefix(out, sent)
    # Of what the recorder had written when the kill came, at most the open chunk (one
    # split.period of stamps) is lost; what was still on its way to it (at most the
    # flow-control window) never reached it. recorder_progress is the newest stamp written
    # of any per-step topic, so both bounds are on the topic furthest on: DDS delivers each
    # topic on its own, and on a loaded machine one topic reached the recorder 0.65 s after
    # the others (every topic is still an exact prefix of what was sent, checked above).
    # One step of slack: the topics of the newest step are written one after the other.
    assert written_ns >= 0
    furthest = max((topic for topic in TOPICS if topic is not contract.SCENARIO_EVENTS),
                   key=lambda topic: kept[topic.name])
    kept_ns = kept[furthest.name] * STEP_NS  # stamps 0 .. kept_ns - 1 step are on disk
    assert written_ns + STEP_NS - kept_ns <= contract.seconds_to_ns(PERIOD) + STEP_NS, \
        (furthest.name, written_ns, kept_ns)
    assert len(sent[furthest.name]) * STEP_NS - kept_ns <= \
        contract.seconds_to_ns(PERIOD) + (WINDOW + 1) * STEP_NS, furthest.name

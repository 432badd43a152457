"""Determinism: lockstep runs of one scenario give identical simulated data.

Three runs of case (a) for 2 s: the default (one process, one executor), ``--processes``
(four processes) and a second default run. Every recorded message payload is compared,
deserialised, per topic and per stamp; the only things allowed to differ are wall-clock
values (the bag's log times, which are receive times and are not compared) and how often a
state was sent again while the graph was starting (a copy, same payload).
"""

from pathlib import Path
import subprocess

import pytest

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag

from support.rosgraph import executable

REPO = Path(__file__).resolve().parents[2]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'
DURATION = 2.0
STEP_NS = 1_000_000
#: Keys of a ``scenario_events`` status that would hold wall-clock values (none today: every
#: ``time_s`` is simulated time); kept here so a future wall-clock key is excluded knowingly.
WALL_CLOCK_KEYS = frozenset()


def stamp_of(topic, msg):
    if topic == contract.CLOCK.name:
        return contract.stamp_to_ns(msg.clock)
    if topic == contract.BEAM_MARKER.name:
        return contract.stamp_to_ns(msg.markers[0].header.stamp)
    return contract.stamp_to_ns(msg.header.stamp)


def simulated(topics):
    """Per topic: stamp -> list of payloads (plain data) in the order recorded."""
    data = {}
    for name, messages in topics.items():
        per_stamp = data.setdefault(name, {})
        for _, msg in messages:
            payload = bag.to_plain(msg)
            if name == contract.SCENARIO_EVENTS.name:
                for status in payload['status']:
                    status['values'] = [kv for kv in status['values']
                                        if kv['key'] not in WALL_CLOCK_KEYS]
            per_stamp.setdefault(stamp_of(name, msg), []).append(payload)
    return data


def run(folder, *mode):
    result = subprocess.run([executable('flexlink'), 'run', str(CASE_A), '--duration',
                             str(DURATION), '--output', str(folder), '--no-analyze', *mode],
                            capture_output=True, text=True, timeout=600, cwd=REPO)
    assert result.returncode == 0, result.stdout + result.stderr
    return bag.read_bag(folder / 'bag')


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp('determinism')
    # One after the other: the three runs share the test session's domain.
    return {'single': run(base / 'single'), 'processes': run(base / 'processes', '--processes'),
            'single_again': run(base / 'single_again')}


def test_every_run_has_every_step(runs):
    steps = int(round(DURATION * 1e9)) // STEP_NS
    for label, topics in runs.items():
        for topic in (*contract.STATE_TOPICS, contract.CLOCK):
            stamps = [stamp_of(topic.name, m) for _, m in topics[topic.name]]
            # In order; a state the plant sent again (its lockstep.resend_period passed while
            # the graph was still starting) repeats its stamp, with the same payload (below).
            assert sorted(set(stamps)) == [k * STEP_NS for k in range(steps + 1)], \
                (label, topic.name)
            assert stamps == sorted(stamps), (label, topic.name)
        for topic in (contract.COMMAND, contract.DESIRED_TIP, contract.CONTROLLER_STATE):
            answered = {stamp_of(topic.name, m) for _, m in topics[topic.name]}
            assert answered == {k * STEP_NS for k in range(steps)}, (label, topic.name)
        assert topics[contract.BEAM_MARKER.name] and topics[contract.SCENARIO_EVENTS.name]


@pytest.mark.parametrize('other', ['processes', 'single_again'])
def test_runs_record_identical_simulated_data(runs, other):
    reference, compared = runs['single'], runs[other]
    expected, got = simulated(reference), simulated(compared)
    names = [t.name for t in contract.RECORDED_TOPICS]
    assert set(expected) == set(got) == set(names)
    for name in names:
        assert sorted(got[name]) == sorted(expected[name]), name
        for stamp, payloads in expected[name].items():
            # exact equality: lockstep makes every float bit-identical; a re-sent state (the
            # graph still starting) is a copy, so each stamp holds one payload, repeated
            distinct = [p for i, p in enumerate(payloads) if p not in payloads[:i]]
            again = [p for i, p in enumerate(got[name][stamp])
                     if p not in got[name][stamp][:i]]
            assert again == distinct, (name, stamp)
    points = [len(m.markers[0].points) for _, m in reference[contract.BEAM_MARKER.name]]
    assert points and min(points) > 0

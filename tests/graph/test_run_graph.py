"""Case (a) end to end through the ROS node graph, with no launch system.

``flexlink run --processes`` starts the plant, controller, scenario and recorder as processes
(what ``ros2 run`` starts; the default runs them in one executor), the bag is read back with
rosbags and compared with the ROS-free batch engine, which must give the same trajectories
(lockstep makes the graph deterministic).
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from flexlink_impedance_controller.runs.bag_data import run_from_bag
from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag

from support.rosgraph import executable, wait_for

REPO = Path(__file__).resolve().parents[2]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'
DURATION = 2.5  # s: past the contact at about 1.7 s
STEP_NS = 1_000_000


def flexlink(*args, timeout=600):
    return subprocess.run([executable('flexlink'), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp('case_a') / 'run'
    result = flexlink('run', str(CASE_A), '--duration', str(DURATION), '--output', str(folder),
                      '--processes')
    assert result.returncode == 0, result.stdout + result.stderr
    return folder, result


@pytest.fixture(scope='module')
def batch_run():
    return run_batch(load_scenario(CASE_A), duration=DURATION).run


def test_bag_has_every_contract_topic_at_the_plant_rate(graph_run):
    folder, _ = graph_run
    topics = bag.read_bag(folder / 'bag')
    steps = int(round(DURATION * 1e9)) // STEP_NS
    expected_states = [k * STEP_NS for k in range(steps + 1)]
    for topic in (*contract.STATE_TOPICS, contract.CLOCK):
        messages = topics[topic.name]
        stamps = sorted({contract.stamp_to_ns(m.clock if topic is contract.CLOCK
                                              else m.header.stamp) for _, m in messages})
        assert stamps == expected_states, topic.name
    # The state of the last step needs no answer: one command per step before it (a state
    # the plant sent again while the graph was starting is answered again, with a copy).
    for topic in (contract.COMMAND, contract.DESIRED_TIP, contract.CONTROLLER_STATE):
        stamps = [contract.stamp_to_ns(m.header.stamp) for _, m in topics[topic.name]]
        assert sorted(set(stamps)) == expected_states[:-1], topic.name
        assert stamps == sorted(stamps), topic.name
    assert topics[contract.BEAM_MARKER.name], 'no beam_marker recorded'
    assert topics[contract.SCENARIO_EVENTS.name]
    custom = bag.bag_custom_data(folder / 'bag')
    # The effective scenario of the run: the file with --duration applied, naming the file.
    recorded = yaml.safe_load(custom['scenario_yaml'])
    original = yaml.safe_load(CASE_A.read_text())
    assert recorded.pop('duration') == DURATION
    original.pop('duration')
    assert recorded == original
    assert custom['scenario_yaml'].splitlines()[0] == (
        f'# effective scenario of a run: {CASE_A} --duration {DURATION:g}')
    assert custom['scenario_file'].endswith('scenario.yaml')


def test_contact_detected_and_gains_switched(graph_run):
    folder, _ = graph_run
    run = run_from_bag(folder / 'bag')
    switches = [e for e in run.events if e['what'] == 'contact_gains']
    assert len(switches) == 1 and switches[0]['accepted']
    assert 1.5 < switches[0]['time_s'] < 1.9
    first_contact = run.t[np.argmax(run.force > 0)]
    assert 1.5 < first_contact <= switches[0]['time_s']
    after = run.t > switches[0]['time_s'] + 0.01
    assert np.all(run.x_d[after][:-1] == pytest.approx(0.18))  # the last state is unanswered
    ends = [e for e in run.events if e['what'] == 'end']
    assert ends and ends[-1]['accepted']


def test_graph_and_batch_give_the_same_trajectories(graph_run, batch_run):
    folder, _ = graph_run
    run = run_from_bag(folder / 'bag')
    assert run.t.size == batch_run.t.size
    for name in ('theta', 'theta_dot', 'x', 'x_dot', 'force'):
        np.testing.assert_allclose(getattr(run, name), getattr(batch_run, name), rtol=0,
                                   atol=1e-9, err_msg=name)
    np.testing.assert_allclose(run.q, batch_run.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.u[:-1], batch_run.u[:-1], rtol=0, atol=1e-9)
    assert [e['time_s'] for e in run.events if e['what'] == 'contact_gains'] == \
        [e['time_s'] for e in batch_run.events if e['what'] == 'contact_gains']


def test_run_leaves_analysis_on_disk(graph_run):
    folder, result = graph_run
    for name in ('summary.json', 'report.md', 'overview.png', 'theta.png', 'theta_dot.png',
                 'q_1.png', 'q_2.png', 'tip_position.png', 'contact_force.png'):
        assert (folder / name).stat().st_size > 0, name
    summary = json.loads((folder / 'summary.json').read_text())
    # 0.8 s of contact: too short to judge its envelope (docs/analysis.md), not 'stable'.
    assert summary['stability'] == 'not resolved' and summary['stable'] is None
    assert summary['setup']['plant']['wall.stiffness'] == 100.0
    assert 1.5 < summary['contact_time_s'] < 1.9
    assert '| ' in (folder / 'report.md').read_text()
    assert str(folder) in result.stdout


def test_analyze_without_figures_writes_the_same_summary_only(graph_run, tmp_path):
    folder, _ = graph_run
    result = flexlink('analyze', str(folder / 'bag'), '--output', str(tmp_path), '--no-figures')
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['summary.json']
    again = json.loads((tmp_path / 'summary.json').read_text())
    first = json.loads((folder / 'summary.json').read_text())
    for summary in (again, first):
        summary.pop('paper_rule_comparison', None)  # with the report, on tuned scenarios
    assert again == first


def test_single_process_gives_the_same_bag_data(tmp_path, batch_run):
    folder = tmp_path / 'single'
    result = flexlink('run', str(CASE_A), '--duration', '0.5', '--output', str(folder),
                      '--single-process', '--no-analyze')
    assert result.returncode == 0, result.stdout + result.stderr
    run = run_from_bag(folder / 'bag')
    size = run.t.size
    assert size == 501
    np.testing.assert_allclose(run.x, batch_run.x[:size], rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.u[:-1], batch_run.u[:size - 1], rtol=0, atol=1e-9)


def test_bad_scenario_file_is_refused_before_any_node_starts(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(CASE_A.read_text().replace('wall.stiffness: 100.0',
                                              'wall.stiffness: -100.0'))
    result = flexlink('run', str(bad), '--output', str(tmp_path / 'never'))
    assert result.returncode == 2
    assert 'bad.yaml' in result.stderr and 'wall.stiffness' in result.stderr
    assert not (tmp_path / 'never').exists()


# SIGTERM to flexlink run is the same handler (tests/test_bad_input.py sends it early, and
# tests/test_faults_signals.py at random instants to the nodes).
@pytest.mark.parametrize('mode, stop', [('--processes', signal.SIGINT),
                                        ('--single-process', signal.SIGINT)])
def test_interrupt_mid_run_leaves_a_readable_bag(tmp_path, mode, stop):
    folder = tmp_path / 'interrupted'
    process = subprocess.Popen([executable('flexlink'), 'run', str(CASE_A), '--output',
                                str(folder), '--no-analyze', mode], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               env=dict(os.environ))
    try:
        # Signal once the recorder has closed the first chunk of the running bag.
        wait_for(lambda: any((folder / 'bag').glob('bag_0.*')),
                 'the recorder closes the first chunk of the bag', timeout=120, process=process)
        process.send_signal(stop)
        process.wait(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    out, err = process.communicate()
    assert process.returncode == 130, (out + err).decode(errors='replace')[-3000:]
    info = bag.bag_info(folder / 'bag')
    assert info['message_count'] > 0
    run = run_from_bag(folder / 'bag')
    assert run.t[-1] >= 0.99  # at least the first chunk, [0, 1) s, is complete
    assert np.all(np.diff(run.t) > 0)
    leftover = subprocess.run(['pgrep', '-f', str(folder)], capture_output=True)
    assert leftover.returncode == 1, 'node processes of the run are still alive'


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-v']))


@pytest.mark.slow
def test_single_process_progress_moves_on_off_a_terminal(tmp_path):
    # The single-process progress line stayed at 0.000 s until the end: the monitor shares
    # the executor with the graph. Off a terminal: one line every 5 s, simulated time rising.
    duration = 30.0  # over 5 s of wall time up to 6 times real time
    result = flexlink('run', str(CASE_A), '--duration', str(duration), '--output',
                      str(tmp_path / 'run'), '--single-process', '--no-analyze')
    assert result.returncode == 0, result.stdout + result.stderr
    simulated = [float(line.split()[1]) for line in result.stderr.splitlines()
                 if line.startswith('  simulated ')]
    assert simulated[-1] == duration
    assert any(0.0 < value < duration for value in simulated), simulated
    assert simulated == sorted(simulated)
    lines = [line for line in result.stderr.splitlines() if line.startswith('  simulated ')]
    assert all(line.endswith('left') for line in lines)
    assert lines[-1].endswith(' 0 s left'), lines[-1]  # at the end nothing is left

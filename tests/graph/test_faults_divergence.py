"""Fault: the state grows without bound; the plant stops and says why, the run ends non-zero.

A growing command sequence drives ``theta`` past ``state.max_abs``: the plant publishes a
'diverged' fault and takes no further step. Through ``flexlink run`` the scenario ends the run
with exit 1 and the bag up to that point is intact and readable.
"""

from pathlib import Path
import subprocess

import numpy as np

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag
from flexlink_msgs_py.ros.qos import qos_profile

from support.rosgraph import executable

REPO = Path(__file__).resolve().parents[2]
STEP_NS = 1_000_000


def test_plant_stops_and_publishes_why(graph):
    graph.start('plant_node', '-p', 'lockstep.start_delay:=0.1', '-p', 'state.max_abs:=0.5',
                '-p', 'wall.enabled:=false')
    qos = qos_profile()
    stamps, faults = [], []
    publisher = graph.node.create_publisher(contract.COMMAND.python_class,
                                            contract.COMMAND.name, qos)

    def on_state(msg):
        t_ns, _ = contract.read_contact_wrench(msg)
        stamps.append(t_ns)
        k = t_ns // STEP_NS
        publisher.publish(contract.build_command(t_ns, 50.0 * k))  # grows with every step

    graph.node.create_subscription(contract.CONTACT_WRENCH.python_class,
                                   contract.CONTACT_WRENCH.name, on_state, qos)
    graph.node.create_subscription(contract.PLANT_FAULTS.python_class,
                                   contract.PLANT_FAULTS.name,
                                   lambda msg: faults.extend(contract.read_events(msg)[1]), qos)
    assert graph.spin_until(lambda: any(f['name'] == 'diverged' for f in faults), 120)
    diverged = [f for f in faults if f['name'] == 'diverged']
    assert len(diverged) == 1 and diverged[0]['level'] == 2
    assert 'plant stopped' in diverged[0]['message']
    assert 'state.max_abs' in diverged[0]['message'] or '0.5' in diverged[0]['message']
    count = len(stamps)
    # A stopped plant neither steps nor re-sends: give it time for several resend periods.
    graph.spin_until(lambda: len(stamps) > count, 3.0)
    assert len(stamps) == count
    assert stamps == sorted(set(stamps))


def test_run_ends_non_zero_and_keeps_the_bag(tmp_path):
    folder = tmp_path / 'run'
    # The start-up transient of case (a) takes a velocity of the state past 1.0.
    scenario = REPO / 'scenarios' / 'case_a.yaml'
    result = subprocess.run([executable('flexlink'), 'run', str(scenario),
                             '--duration', '1.5', '--set', 'state.max_abs=1.0', '--output',
                             str(folder), '--no-analyze'], capture_output=True, text=True,
                            timeout=600, cwd=REPO)
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'plant stopped' in result.stdout
    info = bag.bag_info(folder / 'bag')
    assert info['message_count'] > 0
    assert not list((folder / 'bag').glob('_open_chunk_*'))
    topics = bag.read_bag(folder / 'bag')
    faults = [e for _, m in topics[contract.PLANT_FAULTS.name]
              for e in contract.read_events(m)[1]]
    assert [f['name'] for f in faults] == ['diverged']
    states = [contract.read_joint_states(m) for _, m in topics[contract.JOINT_STATES.name]]
    assert states and all(np.isfinite(v) for state in states for v in state[1:])
    events = [e for _, m in topics[contract.SCENARIO_EVENTS.name]
              for e in contract.read_events(m)[1]]
    ends = [e for e in events if e['what'] == 'end']
    assert ends and ends[-1]['accepted'] == 'false' and 'plant stopped' in ends[-1]['reason']

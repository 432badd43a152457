"""``control.delay_steps = 1``: the predictor, the delayed sampled loop, the protocol rules.

The analysis of the delayed loop is checked against the real plant and the real law stepped
in time with the command applied one period late; the predictor against an independent
integrator of the design model; the gate and the responder against the protocol's rules. The
graph against the batch engine with a delay is in ``test_run_equals_batch.py``.
"""

from pathlib import Path

import pytest


REPO = Path(__file__).resolve().parents[2]
MS = 1_000_000


@pytest.mark.parametrize('plant_delay, controller_delay', [(1, 0), (0, 1)])
def test_a_delay_mismatch_stops_the_plant_and_ends_the_graph(graph, tmp_path, plant_delay,
                                                             controller_delay):
    # Started by hand with different delays, the graph stalled or never ended.
    from flexlink_msgs_py import contract
    from flexlink_msgs_py.ros.qos import qos_profile
    stamps = set()
    graph.node.create_subscription(
        contract.TIP_STATE.python_class, contract.TIP_STATE.name,
        lambda msg: stamps.add(contract.read_tip_state(msg)[0]), qos_profile())
    logs = {name: tmp_path / f'{name}.log' for name in ('plant', 'controller', 'scenario')}
    processes = {
        'plant': graph.start('plant_node', '-p', f'control.delay_steps:={plant_delay}',
                             log=logs['plant']),
        'controller': graph.start('controller_node', '-p',
                                  f'control.delay_steps:={controller_delay}',
                                  log=logs['controller']),
        'scenario': graph.start('scenario_node', '-p',
                                f'scenario_file:={REPO / "scenarios" / "case_a.yaml"}', '-p',
                                'duration:=0.5', log=logs['scenario']),
    }
    assert graph.spin_until(lambda: all(p.poll() is not None for p in processes.values()), 120)
    codes = {name: p.returncode for name, p in processes.items()}
    assert codes == {'plant': 1, 'controller': 0, 'scenario': 1}
    plant_log = logs['plant'].read_text(errors='replace')
    refusals = [line for line in plant_log.splitlines() if 'delay_steps' in line]
    assert len(refusals) == 1 and 'give both nodes the same value' in refusals[0], plant_log
    assert f'the plant has control.delay_steps = {plant_delay}' in refusals[0]
    ended = logs['scenario'].read_text(errors='replace').strip().splitlines()[-1]
    assert ended.startswith('scenario: plant stopped') and 'delay_steps' in ended
    # No step on the refused command: the delayed plant steps its first instant on the held
    # command (no command can exist for it), the other none.
    assert max(stamps, default=0) <= plant_delay * MS

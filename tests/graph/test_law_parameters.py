"""A law's own parameters on the one parameter route (``law_params``).

The example law declares ``hub_impedance.force_feedback``: parameter files, scenario files and
``--set`` take it for that law (and refuse it, one line, exit 2, for another), the controller
node declares it with a descriptor and validates live changes through the law's check, and
the node graph equals ``flexlink batch`` bit for bit with it set and switched at contact.
"""

import subprocess

import pytest

from flexlink_examples.hub_impedance import FORCE_FEEDBACK
from support.rosgraph import executable
from support.laws import CASE_A, EXAMPLE, own_parameter_scenario as scenario_text, REPO
from support.run_compare import compare

OWN = FORCE_FEEDBACK.name


def test_an_unknown_parameter_for_the_chosen_law_exits_2_with_one_line(tmp_path):
    for command in ('batch', 'run'):
        output = tmp_path / command
        result = subprocess.run(
            [executable('flexlink'), command, str(CASE_A), '--duration', '0.1', '--output',
             str(output), '--set', f'{OWN}=0.5'], cwd=REPO, capture_output=True, text=True,
            timeout=120)
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and f"unknown parameter '{OWN}'" in lines[0]
        assert not output.exists()


def test_the_node_declares_and_validates_the_own_parameter(graph):
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters
    graph.start('controller_node', '-p', f'controller.law:={EXAMPLE}', '-p',
                'validation.strict:=false', '-p', f'{OWN}:=0.5')
    response = graph._call(DescribeParameters, 'impedance_controller/describe_parameters',
                           DescribeParameters.Request(names=[OWN]), 60)
    descriptor, = response.descriptors
    assert descriptor.type == ParameterType.PARAMETER_DOUBLE and not descriptor.read_only
    assert descriptor.additional_constraints == FORCE_FEEDBACK.rule()
    assert descriptor.description.startswith('Fraction rho of the measured contact force')
    rho_range, = descriptor.floating_point_range
    assert (rho_range.from_value, rho_range.to_value) == (0.0, 2.0)
    assert graph.get_parameters('impedance_controller', [OWN]) == {OWN: 0.5}
    result, = graph.set_parameters('impedance_controller', {OWN: 2.5})  # rclpy's range check
    assert not result.successful and '2.5' in result.reason and 'Max: 2.0' in result.reason
    # The law's check in the on-set callback: with strict validation rho = 0.5 leaves the
    # contact loop unstable (refused, naming the rule), rho = 0 (a hub PD) is accepted.
    result = graph.set_parameters_atomically('impedance_controller',
                                             {'validation.strict': True})
    assert not result.successful
    assert result.reason.startswith('hub_impedance: sampled contact closed loop unstable for '
                                    'k_e = 100 N/m at control.period = 0.001 s')
    result = graph.set_parameters_atomically('impedance_controller',
                                             {'validation.strict': True, OWN: 0.0})
    assert result.successful, result.reason
    assert graph.get_parameters('impedance_controller', [OWN, 'validation.strict']) == \
        {OWN: 0.0, 'validation.strict': True}


def test_the_graph_equals_batch_with_the_own_parameter_set_and_switched(tmp_path):
    # The law and rho in the scenario's free gains, rho switched at contact (0.6 s: a live
    # change of the controller node through the scenario node), in four processes.
    path = tmp_path / 'own.yaml'
    path.write_text(scenario_text(f'    controller.law: {EXAMPLE}\n    {OWN}: 0.5\n',
                                  f'    {OWN}: 0.2\n'))
    code, run, _ = compare(tmp_path, str(path), ['--processes'])
    assert code == 0
    switch = next(e for e in run.events if e['what'] == 'contact_gains')
    assert switch['accepted'] and switch['time_s'] == pytest.approx(0.6)
    assert f'{OWN} = 0.2' in switch['reason']

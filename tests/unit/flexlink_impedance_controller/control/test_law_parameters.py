"""A law's own parameters on the one parameter route (``law_params``).

The example law declares ``hub_impedance.force_feedback``: parameter files, scenario files and
``--set`` take it for that law (and refuse it, one line, exit 2, for another), the controller
node declares it with a descriptor and validates live changes through the law's check, and
the node graph equals ``flexlink batch`` bit for bit with it set and switched at contact.
"""

import textwrap

import numpy as np
import pytest

from flexlink_examples.hub_impedance import FORCE_FEEDBACK, HubImpedanceLaw
from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.control.law_interface import LawError, load_law
from flexlink_impedance_controller.control.law_parameters import (
    controller_node_specs, law_name_in, law_own_specs, own_specs)
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import load_scenario, ScenarioError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_msgs_py.params import ParameterError
from support.laws import CASE_A, EXAMPLE, own_parameter_scenario as scenario_text

OWN = FORCE_FEEDBACK.name
SETS = [f'controller.law={EXAMPLE}', 'validation.strict=false']

OWN_LAWS = textwrap.dedent('''
    from flexlink_msgs_py.params import ParamSpec, ParamTable
    from flexlink_examples.hub_impedance import HubImpedanceLaw


    class Unnamespaced(HubImpedanceLaw):
        parameters = ParamTable(HubImpedanceLaw.parameters.specs
                                + (ParamSpec('gain.x', float, 1.0, 'a gain'),))


    class FamilyName(HubImpedanceLaw):
        name = 'impedance'
        parameters = ParamTable(HubImpedanceLaw.parameters.specs
                                + (ParamSpec('impedance.extra', float, 1.0, 'a gain'),))
''')


def test_the_example_declares_its_own_parameter_and_the_route_carries_it():
    assert own_specs(HubImpedanceLaw) == (FORCE_FEEDBACK,)
    assert law_own_specs(EXAMPLE) == (FORCE_FEEDBACK,)
    assert law_own_specs('sliding_mode') == () and law_own_specs('collocated_pd') == ()
    assert controller_node_specs(EXAMPLE) == tuple(CONTROLLER_NODE_SPECS) + (FORCE_FEEDBACK,)
    assert law_name_in(None, {}, {'controller.law': 'x'}) == 'x'
    assert law_name_in() == 'sliding_mode'


@pytest.mark.parametrize('name, needle', [
    ('ownlaws:Unnamespaced', 'Unnamespaced.parameters names gain.x, not a controller '
                             'parameter nor hub_impedance.<parameter>'),
    ('ownlaws:FamilyName', "its name 'impedance' cannot namespace them"),
])
def test_own_parameters_must_be_namespaced_by_the_laws_name(tmp_path, monkeypatch, name,
                                                            needle):
    (tmp_path / 'ownlaws.py').write_text(OWN_LAWS)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(LawError) as refused:
        load_law(name)
    assert needle in str(refused.value) and '\n' not in str(refused.value)


def test_the_core_validates_and_uses_the_own_parameter():
    defaults = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}
    values = {**defaults, 'controller.law': EXAMPLE, 'validation.strict': False}
    core = ControllerCore(values)
    assert core.values[OWN] == 1.0 and core.design.force_feedback == 1.0
    # The force term is scaled by rho: the sampled contact loop moves with it, free does not.
    half = ControllerCore({**values, OWN: 0.5})
    assert half.design.force_feedback == 0.5
    assert half.analysis.spectral_radii[0] == core.analysis.spectral_radii[0]
    assert half.analysis.spectral_radii[1] < core.analysis.spectral_radii[1]
    accepted, reason = core.try_set({OWN: 3.0})
    assert not accepted and reason == (f'{OWN} = 3.0 refused: must be float in [0, 2]')
    accepted, _ = core.try_set({OWN: 0.0})
    assert accepted and core.pending


def test_set_file_and_scenario_give_the_own_parameter(tmp_path):
    scenario = load_scenario(CASE_A)
    by_set = resolve_run(scenario, SETS + [f'{OWN}=0.25'], check_design=False)
    assert by_set.controller[OWN] == 0.25 and by_set.scenario.pinned[OWN] == 0.25
    default = resolve_run(scenario, SETS, check_design=False)
    assert default.controller[OWN] == 1.0
    params = tmp_path / 'params.yaml'
    params.write_text(textwrap.dedent(f'''\
        impedance_controller:
          ros__parameters:
            controller.law: {EXAMPLE}
            validation.strict: false
            hub_impedance: {{force_feedback: 0.75}}
        '''))
    by_file = resolve_run(scenario, params_file=params, check_design=False)
    assert by_file.controller[OWN] == 0.75
    assert by_file.controller['controller.law'] == EXAMPLE
    # --set over the file
    assert resolve_run(scenario, [f'{OWN}=0.5'], params, check_design=False).controller[OWN] \
        == 0.5
    path = tmp_path / 'own.yaml'
    path.write_text(scenario_text(f'    controller.law: {EXAMPLE}\n    {OWN}: 0.5\n',
                                  f'    {OWN}: 0.2\n'))
    from_file = resolve_run(load_scenario(path), check_design=False)
    assert from_file.controller[OWN] == 0.5
    assert from_file.scenario.contact_gains == {OWN: 0.2, 'impedance.stiffness': 12.5}


def test_the_own_parameter_is_refused_for_another_law(tmp_path):
    scenario = load_scenario(CASE_A)
    with pytest.raises(ParameterError, match=f"unknown parameter '{OWN}'"):
        resolve_run(scenario, [f'{OWN}=0.5'], check_design=False)
    with pytest.raises(ParameterError, match="unknown parameter 'hub_impedance.gain'"):
        resolve_run(scenario, SETS + ['hub_impedance.gain=0.5'], check_design=False)
    with pytest.raises(ParameterError, match=f'{OWN} = 5.0 refused: must be float in'):
        resolve_run(scenario, SETS + [f'{OWN}=5'], check_design=False)
    path = tmp_path / 'no_law.yaml'
    path.write_text(scenario_text(f'    {OWN}: 0.5\n'))
    with pytest.raises(ScenarioError, match=f"free.gains.{OWN}: unknown parameter; a law's "
                                            'own parameter'):
        load_scenario(path)
    params = tmp_path / 'params.yaml'
    params.write_text(f'impedance_controller:\n  ros__parameters:\n    {OWN}: 0.5\n')
    with pytest.raises(ParameterError, match=f"unknown parameter '{OWN}'"):
        resolve_run(scenario, params_file=params, check_design=False)


def test_the_own_parameter_goes_in_the_controllers_section_of_a_file(tmp_path):
    # A wildcard section is checked against every node's table (a node started by hand with
    # the file does so too): the law's own parameter belongs to the controller's section.
    params = tmp_path / 'params.yaml'
    params.write_text(f'/**:\n  ros__parameters:\n    controller.law: {EXAMPLE}\n'
                      f'    {OWN}: 0.5\n')
    with pytest.raises(ParameterError, match=f"section '/[*][*]': unknown parameter '{OWN}'"):
        resolve_run(load_scenario(CASE_A), params_file=params, check_design=False)
    params.write_text(f'/**:\n  ros__parameters:\n    controller.law: {EXAMPLE}\n'
                      f'impedance_controller:\n  ros__parameters:\n    {OWN}: 0.5\n')
    assert resolve_run(load_scenario(CASE_A), params_file=params,
                       check_design=False).controller[OWN] == 0.5


def test_batch_runs_the_own_parameter(tmp_path):
    scenario = load_scenario(CASE_A)
    one = run_batch(scenario, SETS, 0.3).run
    half = run_batch(scenario, SETS + [f'{OWN}=0.5'], 0.3).run
    explicit = run_batch(scenario, SETS + [f'{OWN}=1.0'], 0.3).run
    np.testing.assert_array_equal(one.u, explicit.u)
    # No contact in 0.3 s: the force is zero, rho changes nothing ...
    np.testing.assert_array_equal(one.u, half.u)
    # ... until the tip starts against the wall.
    against = ['wall.position=0.0795']
    pushed = run_batch(scenario, SETS + against, 0.3).run
    pushed_half = run_batch(scenario, SETS + against + [f'{OWN}=0.5'], 0.3).run
    assert np.max(pushed.force) > 0 and not np.array_equal(pushed.u, pushed_half.u)

"""The one parameter route of a run (``runparams.resolve_run``) and the parameter tables."""

from pathlib import Path
import re

import pytest

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.runs.parameters import (
    parse_plant_sets, RECORDER_WINDOW, resolve_run, simulated_plant_values)
from flexlink_impedance_controller.scenario.schema import load_scenario, ScenarioError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS, ControllerSettings
from flexlink_msgs_py.params import (
    markdown_table, ParameterError, ParamSpec, ParamTable, typed_settings)
from flexlink_plant.model import BeamParameters
from flexlink_plant.params import PLANT_SPECS
from flexlink_plant.contact import WallParameters

REPO = Path(__file__).resolve().parents[4]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'


def case_a():
    return load_scenario(CASE_A)


def params_file(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    return path


def test_precedence_defaults_file_scenario_set(tmp_path):
    # case_a.yaml sets wall.stiffness (100) and impedance.stiffness (16) but not
    # command.max_abs or reaching.boundary_layer: each layer shows where it is the top one.
    path = params_file(tmp_path, (
        '/**:\n  ros__parameters:\n    command.max_abs: 500.0\n    wall.stiffness: 5.0\n'
        'impedance_controller:\n  ros__parameters:\n    reaching.boundary_layer: 0.02\n'
        '    impedance.stiffness: 3.0\n'))
    plain = resolve_run(case_a())
    assert plain.plant['command.max_abs'] == 1e4
    assert plain.controller['reaching.boundary_layer'] == 0.01
    layered = resolve_run(case_a(), params_file=path)
    assert layered.plant['command.max_abs'] == 500.0  # file over default
    assert layered.controller['reaching.boundary_layer'] == 0.02
    assert layered.plant['wall.stiffness'] == 100.0  # scenario over file
    assert layered.controller['impedance.stiffness'] == 16.0
    pinned = resolve_run(case_a(), ['wall.stiffness=7.0', 'impedance.stiffness=14.0'], path)
    assert pinned.plant['wall.stiffness'] == 7.0  # --set over everything
    assert pinned.controller['impedance.stiffness'] == 14.0
    # The effective scenario carries the layers: it alone reproduces the values.
    again = resolve_run(pinned.scenario)
    assert again.plant == pinned.plant and again.controller == pinned.controller


def test_set_pins_a_parameter_against_the_contact_switch():
    parameters = resolve_run(case_a(), ['impedance.stiffness=20.0'])
    scenario = parameters.scenario
    assert scenario.pinned == {'impedance.stiffness': 20.0}
    assert scenario.free_gains['impedance.stiffness'] == 20.0
    assert 'impedance.stiffness' not in scenario.contact_gains
    assert scenario.contact_pinned == {'impedance.stiffness': 12.5}
    result = run_batch(case_a(), ['impedance.stiffness=20.0'], duration=2.0)
    switch = next(e for e in result.run.events if e['what'] == 'contact_gains')
    assert switch['accepted']
    assert 'pinned by --set, left as set: impedance.stiffness = 20.0 (scenario: 12.5)' in \
        switch['reason']
    # The measured contact of the pinned run (the batch figure).
    assert result.run.t[result.run.force > 0][0] == pytest.approx(1.700, abs=1e-9)


def test_shared_parameters_have_one_value(tmp_path):
    path = params_file(tmp_path, (
        'flexlink_plant:\n  ros__parameters:\n    beam.tip_mass: 0.7\n'
        'impedance_controller:\n  ros__parameters:\n    beam.tip_mass: 0.6\n'))
    with pytest.raises(ParameterError, match='beam.tip_mass is 0.7 for flexlink_plant but '
                       '0.6 for impedance_controller'):
        resolve_run(case_a(), params_file=path)
    same = params_file(tmp_path, 'flexlink_plant:\n  ros__parameters:\n    beam.tip_mass: 0.7\n')
    parameters = resolve_run(case_a(), params_file=same)
    assert parameters.plant['beam.tip_mass'] == parameters.controller['beam.tip_mass'] == 0.7
    sampling = resolve_run(case_a(), ['control.period=0.002', 'plant.step=0.0005',
                                      'reaching.alpha=400.0'])
    assert sampling.plant['control.period'] == sampling.controller['control.period'] == 0.002


@pytest.mark.parametrize('sets, error, text', [
    (['plant.duration=1.0'], ScenarioError, 'pinned.plant.duration: is set from the '
     "scenario's duration"),
    (['plant.step=0.002'], ParameterError, 'control.period = 0.001 s refused: must be a whole '
     'multiple of plant.step = 0.002 s'),
    (['control.period=0.0015'], ParameterError, 'whole multiple'),
    (['control.period=0.002'], DesignError, 'free-phase gains refused: .*spectral radius'),
    (['vibration.poles=[-1.0, 4.0]'], DesignError, 'expected 4 numbers'),
    (['no.such=1'], ParameterError, "unknown parameter 'no.such'"),
    (['wall.stiffness=-1'], ParameterError, r'wall.stiffness = -1.0 refused: must be float in '
     r'\[0, 1e\+07\]'),
    (['design.modes=5'], DesignError, 'plant.modes = 4 refused: must be >= design.modes = 5'),
])
def test_refusals_name_the_value_and_the_rule(sets, error, text):
    with pytest.raises(error, match=text):
        resolve_run(case_a(), sets)


def test_simulated_plant_is_the_one_rule_of_run_and_design():
    # --plant-set of flexlink run/batch and flexlink design: one parser, one rule.
    changes = parse_plant_sets(['beam.tip_mass=0.7', 'plant.modes=3', 'beam.tip_mass=0.72'])
    assert changes == {'beam.tip_mass': 0.72, 'plant.modes': 3}
    nominal = resolve_run(case_a())
    simulated = simulated_plant_values(nominal.plant, changes, 2)
    assert simulated == dict(nominal.plant, **changes)
    assert nominal.plant['beam.tip_mass'] == 0.66  # a new dict; the nominal one is kept
    parameters = resolve_run(case_a(), plant_sets=['beam.tip_mass=0.72', 'plant.modes=3'])
    assert parameters.plant == simulated
    assert parameters.controller['beam.tip_mass'] == 0.66
    assert parameters.controller['plant.modes'] == 4
    with pytest.raises(ParameterError, match="--plant-set 'impedance.mass=1': unknown "
                       "parameter 'impedance.mass'; known: beam.area_moment"):
        parse_plant_sets(['impedance.mass=1'])
    with pytest.raises(ValueError, match='expected beam.. or plant.modes, found wall.stiffness'):
        simulated_plant_values(nominal.plant, {'wall.stiffness': 5.0})
    with pytest.raises(ParameterError, match='^plant.modes = 1 refused: must be >= '
                       'design.modes = 2$'):
        simulated_plant_values(nominal.plant, {'plant.modes': 1}, 2)
    # A simulated plant with fewer modes than the controller measures is refused before the
    # run (it was an internal error of the law at the first step).
    with pytest.raises(ParameterError, match='case_a.yaml: simulated plant: plant.modes = 1 '
                       'refused: must be >= design.modes = 2'):
        resolve_run(case_a(), plant_sets=['plant.modes=1'])


def test_plant_duration_in_a_scenario_or_file_is_refused(tmp_path):
    scenario = CASE_A.read_text().replace('plant:\n', 'plant:\n  plant.duration: 1.0\n', 1)
    path = tmp_path / 'with_duration.yaml'
    path.write_text(scenario)
    with pytest.raises(ScenarioError, match='plant.plant.duration'):
        load_scenario(path)
    file = params_file(tmp_path, 'flexlink_plant:\n  ros__parameters:\n    plant.duration: 1.0\n')
    with pytest.raises(ParameterError, match='plant.duration is set from'):
        resolve_run(case_a(), params_file=file)


def test_run_only_values_of_the_plant_node():
    parameters = resolve_run(case_a(), duration=2.5)
    values = parameters.plant_node_values()
    assert values['plant.duration'] == 2.5
    assert values['sync.recorder_window'] == RECORDER_WINDOW
    given = resolve_run(case_a(), ['sync.recorder_window=7']).plant_node_values()
    assert given['sync.recorder_window'] == 7


def test_typed_settings_follow_their_tables():
    for cls in (BeamParameters, WallParameters, ControllerSettings):
        defaults = cls.defaults()
        assert defaults.as_values() == cls.TABLE.defaults()
        for spec in cls.TABLE:
            if spec.kind is float and spec.low is not None and spec.low > 0:
                with pytest.raises(ParameterError, match=re.escape(spec.name)):
                    cls.from_values({spec.name: spec.low / 2})
    with pytest.raises(TypeError, match='wall.enabled'):
        WallParameters.defaults(enabled='yes')
    table = ParamTable([ParamSpec('a.b', float, 1.0, 'A value')], prefix='a.')
    with pytest.raises(TypeError, match='fields'):
        @typed_settings(table)
        class Wrong:
            c: float


def test_every_parameter_is_declared_once():
    names = [spec.name for spec in PLANT_SPECS]
    assert len(names) == len(set(names))
    shared = {spec.name for spec in PLANT_SPECS} & {spec.name for spec in CONTROLLER_NODE_SPECS}
    assert shared == {spec.name for spec in BeamParameters.TABLE} | {
        'plant.modes', 'plant.step', 'control.period', 'control.delay_steps'}
    by_name = {spec.name: spec for spec in PLANT_SPECS}
    for spec in CONTROLLER_NODE_SPECS:
        if spec.name in by_name:
            assert spec is by_name[spec.name]


@pytest.mark.parametrize('marker, specs', [('plant', PLANT_SPECS),
                                           ('controller', CONTROLLER_NODE_SPECS)])
def test_docs_parameter_tables_are_generated_from_the_specs(marker, specs):
    page = (REPO / 'docs' / 'parameters.md').read_text()
    begin = f'<!-- parameter table: {marker} (generated: tests check it) -->\n'
    assert begin in page
    body = page.split(begin, 1)[1].split('<!-- end of table -->', 1)[0]
    assert body == markdown_table(specs), (
        'docs/parameters.md table out of date; regenerate with docs/update_parameter_tables.py')


def _yaml_route(spec, text):
    """_parse_value's result without the number shortcut: (value repr) or the refusal."""
    from flexlink_msgs_py import params
    shortcut = params._plain_number
    params._plain_number = lambda spec, raw: None
    try:
        return _outcome(spec, text)
    finally:
        params._plain_number = shortcut


def _outcome(spec, text):
    from flexlink_msgs_py.params import _parse_value
    try:
        return repr(_parse_value(spec, text, 'x'))
    except ParameterError as error:
        return f'refused: {error}'


@pytest.mark.parametrize('kind', [float, int])
def test_number_shortcut_reads_every_text_as_yaml_does(kind):
    import random
    spec = ParamSpec('x', kind, kind(0), 'a number')
    rng = random.Random(5)
    texts = ['0', '-0', '+0', '00', '010', '-010', '1_000', '7', '+7', '-7', ' 12 ', '1e3',
             '1E+3', '1e-3', '2.5e-3', '.5', '+.5', '-.5e2', '5.', '-0.0', '0.0', '00.5',
             '1e999', '-1.0e999', 'nan', '.nan', '.inf', '-.inf', '0x10', '0o7', '1:30', '1.2.3',
             '', 'e5', '1e', '1.5e+', 'true', '[1]', '12abc']
    for _ in range(300):
        value = rng.choice([rng.uniform(-1e3, 1e3), 10.0 ** rng.uniform(-12, 12),
                            -10.0 ** rng.uniform(-300, 300), float(rng.randint(-99, 99))])
        texts += [repr(value), f'{value:g}', f'{value:.3e}', str(int(value))]
    for text in texts:
        assert _outcome(spec, text) == _yaml_route(spec, text), text

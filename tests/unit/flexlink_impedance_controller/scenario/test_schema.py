"""Tests of the scenario schema and its loader."""

from pathlib import Path

import pytest

from support.scenario_files import VALID, write
from flexlink_impedance_controller.scenario.schema import (
    DesiredTrajectory, load_scenario, scenario_from_dict, ScenarioError, TrajectoryKind)

SCENARIO_DIR = Path(__file__).resolve().parents[4] / 'scenarios'
CASES = ('case_a', 'case_b', 'case_c_k8', 'case_c_k15')


@pytest.mark.parametrize('case', CASES)
def test_every_scenario_file_loads(case):
    scenario = load_scenario(SCENARIO_DIR / f'{case}.yaml')
    assert scenario.name == case
    assert scenario.duration_s == 5.0
    assert scenario.wall_position_m == 0.16
    assert scenario.plant_params['initial.tip_position'] == 0.08
    assert scenario.free_desired.evaluate(1.6)[0] == pytest.approx(0.16)
    assert scenario.contact_desired.position_m == pytest.approx(0.18)
    assert scenario.free_gains['impedance.stiffness'] == 16.0
    assert scenario.contact_gains['impedance.mass'] == 0.06
    assert scenario.contact_gains['impedance.damping'] == 1.8
    assert 'name:' in scenario.raw_text


def test_case_parameters():
    stiffness = {name: load_scenario(SCENARIO_DIR / f'{name}.yaml') for name in CASES}
    assert stiffness['case_a'].wall_stiffness_n_per_m == 100.0
    assert stiffness['case_b'].wall_stiffness_n_per_m == 1000.0
    assert stiffness['case_c_k8'].contact_gains['impedance.stiffness'] == 8.0
    assert stiffness['case_c_k15'].contact_gains['impedance.stiffness'] == 15.0
    assert stiffness['case_c_k8'].wall_stiffness_n_per_m == 100.0
    assert 'k_e = 100' in stiffness['case_c_k15'].description


def test_valid_text_loads_with_defaults(tmp_path):
    scenario = load_scenario(write(tmp_path, VALID.replace('duration: 2.0\n', '')))
    assert scenario.duration_s == 5.0
    assert scenario.description == ''


def test_nested_keys_are_accepted(tmp_path):
    text = VALID.replace('  wall.position: 0.16\n  wall.stiffness: 100.0\n',
                         '  wall:\n    position: 0.2\n    stiffness: 100.0\n')
    scenario = load_scenario(write(tmp_path, text))
    assert scenario.wall_position_m == 0.2
    assert scenario.contact_desired.position_m == pytest.approx(0.22)


@pytest.mark.parametrize('old, new, key, rule', [
    # unknown keys
    ('duration: 2.0', 'durration: 2.0', 'durration', 'unknown key'),
    ('  wall.stiffness: 100.0', '  wall.stiffnes: 100.0', 'plant.wall.stiffnes',
     'unknown parameter'),
    ('    impedance.mass: 0.06', '    impedance.mas: 0.06', 'free.gains.impedance.mas',
     'unknown parameter'),
    ('{kind: ramp, start: 0.08, rate: 0.05}', '{kind: ramp, start: 0.08, rate: 0.05, x: 1}',
     'free.desired.x', 'unknown key'),
    ('    impedance.stiffness: 12.5', '    control.period: 0.001', 'contact.gains.control.period',
     'cannot be switched'),
    # wrong types
    ('duration: 2.0', 'duration: two', 'duration', 'must be a float'),
    ('debounce_steps: 3', 'debounce_steps: 2.5', 'contact.detect.debounce_steps',
     'must be an integer'),
    ('  wall.stiffness: 100.0', '  wall.stiffness: [1]', 'plant.wall.stiffness',
     'must be a float'),
    ('rate: 0.05', 'rate: true', 'free.desired.rate', 'must be a float'),
    ('kind: ramp', 'kind: sine', 'free.desired.kind', "'ramp' or 'constant'"),
    # missing values
    ('name: test', 'name:', 'name', 'missing value'),
    (', rate: 0.05}', '}', 'free.desired.rate', 'missing required key'),
    ('force_threshold: 0.05, ', '', 'contact.detect.force_threshold', 'missing required key'),
    ('    impedance.mass: 0.06', '    impedance.mass:', 'free.gains.impedance.mass',
     'missing value'),
    # impossible numbers
    ('duration: 2.0', 'duration: 0.0', 'duration', 'must be > 0'),
    ('duration: 2.0', 'duration: .nan', 'duration', 'finite'),
    ('  wall.stiffness: 100.0', '  wall.stiffness: -100.0', 'plant.wall.stiffness',
     'in [0, 1e+07]'),
    ('    impedance.stiffness: 12.5', '    impedance.stiffness: -12.5',
     'contact.gains.impedance.stiffness', 'refused'),
    ('force_threshold: 0.05', 'force_threshold: 0.0', 'contact.detect.force_threshold',
     'must be > 0'),
    ('debounce_steps: 3', 'debounce_steps: 0', 'contact.detect.debounce_steps',
     'in [1, 1000000]'),
    # ranges of every key (a debounce longer than any run never detects the contact; a ramp
    # of 1e300 m/s overflowed)
    ('debounce_steps: 3', 'debounce_steps: 100000000000000000000000',
     'contact.detect.debounce_steps', 'must be an integer in [1, 1000000], found an integer of '
     '24 digits'),
    ('rate: 0.05', 'rate: 1.0e+300', 'free.desired.rate', 'in [-10, 10]'),
    ('start: 0.08', 'start: -11.0', 'free.desired.start', 'in [-10, 10]'),
    ('force_threshold: 0.05', 'force_threshold: 1.0e+9', 'contact.detect.force_threshold',
     'in (0, 1e+06]'),
    ('offset_from_wall: 0.02', 'offset_from_wall: 25.0', 'contact.desired.offset_from_wall',
     'in (0, 20]'),
    ('offset_from_wall: 0.02', 'position: 11.0', 'contact.desired.position', 'in [-10, 10]'),
    ('duration: 2.0', 'duration: ' + '1' * 400, 'duration', 'found an integer of 400 digits'),
    ('  wall.stiffness: 100.0', '  wall.stiffness: ' + '9' * 400, 'plant.wall.stiffness',
     'an integer of 400 digits refused'),
    ('offset_from_wall: 0.02', 'offset_from_wall: -0.02', 'contact.desired.offset_from_wall',
     'must be > 0'),
    ('offset_from_wall: 0.02', 'position: 0.1', 'contact.desired.position',
     'behind the wall'),
    ('{kind: constant, offset_from_wall: 0.02}', '{kind: ramp, offset_from_wall: 0.02}',
     'contact.desired.kind', "must be 'constant'"),
])
def test_bad_files_are_refused(tmp_path, old, new, key, rule):
    assert old in VALID
    path = write(tmp_path, VALID.replace(old, new, 1), 'bad_case.yaml')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert 'bad_case.yaml' in message
    assert f': {key}:' in message
    assert rule in message


def test_missing_required_section(tmp_path):
    text = VALID[:VALID.index('free:')]
    with pytest.raises(ScenarioError, match=r'bad\.yaml: free: missing required key'):
        load_scenario(write(tmp_path, text, 'bad.yaml'))


def test_malformed_yaml_is_refused(tmp_path):
    path = write(tmp_path, 'name: [unclosed\nfree: {', 'broken.yaml')
    with pytest.raises(ScenarioError,
                       match=r'broken\.yaml: scenario file is not valid YAML \(line 2, column'):
        load_scenario(path)


def test_not_a_mapping_and_missing_file(tmp_path):
    # It said "list.yaml: : must be a mapping", an empty field name.
    with pytest.raises(ScenarioError, match=r'^\S*list.yaml: a scenario is a mapping of its '
                       r'keys \(name, free, ...\), found list$'):
        load_scenario(write(tmp_path, '- 1\n- 2\n', 'list.yaml'))
    with pytest.raises(ScenarioError, match=r'^\S*int.yaml: key 1: keys must be text, found '
                       'int$'):
        load_scenario(write(tmp_path, '1: 2\nname: x\n', 'int.yaml'))
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(tmp_path / 'absent.yaml')
    with pytest.raises(ScenarioError, match='empty file'):
        load_scenario(write(tmp_path, '', 'empty.yaml'))


def test_scenario_from_dict_names_source():
    with pytest.raises(ScenarioError, match='^my-source: duration: must be > 0'):
        scenario_from_dict({'name': 'x', 'duration': -1.0,
                            'free': {'desired': {'kind': 'constant', 'position': 0.1}}},
                           source='my-source')


def test_scenario_is_an_error_subclass_of_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_desired_trajectory_kind_is_the_enum(tmp_path):
    scenario = load_scenario(write(tmp_path, VALID))
    assert scenario.free_desired.kind is TrajectoryKind.RAMP
    assert scenario.contact_desired.kind is TrajectoryKind.CONSTANT
    assert DesiredTrajectory('constant', position_m=0.1).kind is TrajectoryKind.CONSTANT
    with pytest.raises(ValueError, match="kind must be one of ramp, constant, found 'sine'"):
        DesiredTrajectory('sine')


def test_scenario_rules_are_the_parameter_tables(tmp_path):
    # No second copy of the rules: a value the controller table refuses is refused in a
    # scenario with the table's rule text.
    from flexlink_impedance_controller.design.settings import CONTROLLER_TABLE
    rule = CONTROLLER_TABLE.by_name['impedance.mass'].rule()
    with pytest.raises(ScenarioError, match=r'free.gains.impedance.mass: .*refused: must be '
                       + rule.replace('[', r'\[').replace(']', r'\]')):
        load_scenario(write(tmp_path, VALID.replace('mass: 0.06', 'mass: -0.06')))
    with pytest.raises(ScenarioError, match='free.gains.impedance.bogus: unknown parameter'):
        load_scenario(write(tmp_path, VALID.replace('impedance.mass', 'impedance.bogus')))

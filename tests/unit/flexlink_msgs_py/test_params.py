"""Parameter specs and tables: flexlink_msgs_py.params (no rclpy)."""

import math

import pytest

from flexlink_msgs_py.params import (
    flatten_parameters, load_params_file, markdown_table, ParameterError, ParameterTypeError,
    ParamSpec, ParamTable, parse_set_option, resolve_parameters, typed_settings, validate_value)
from flexlink_plant.params import WALL_SPECS

GAIN = ParamSpec('gain.k', float, 2.0, 'A gain [1/s]', '1/s', 0.0, 10.0, low_open=True)
COUNT = ParamSpec('gain.count', int, 3, 'How many', '', 1, 5)
MODE = ParamSpec('gain.mode', str, 'a', 'Which', choices=('a', 'b'))
POLES = ParamSpec('gain.poles', list, [], 'Poles [rad/s]', 'rad/s', -100.0, 100.0)
ON = ParamSpec('gain.on', bool, True, 'Switch')
TABLE = ParamTable((GAIN, COUNT, MODE, POLES, ON), prefix='gain.')


@typed_settings(TABLE)
class Gains:
    k: float
    count: int
    mode: str
    poles: tuple
    on: bool

    def _check(self):
        if self.count > 4 and not self.on:
            raise ParameterError('gain.count > 4 needs gain.on')


def test_rule_names_the_type_bounds_and_choices():
    assert GAIN.rule() == 'float in (0, 10]'
    assert POLES.rule() == 'list of floats in [-100, 100]'
    assert MODE.rule() == "str one of 'a', 'b'"


@pytest.mark.parametrize('spec, value, expected', [
    (GAIN, 3, 3.0), (COUNT, 2, 2), (ON, False, False), (POLES, (1, 2.5), [1.0, 2.5]),
    (MODE, 'b', 'b')])
def test_validate_value_converts_only_ints_to_floats(spec, value, expected):
    result = validate_value(spec, value)
    assert result == expected and type(result) is type(expected)


@pytest.mark.parametrize('spec, value, error, text', [
    (GAIN, 0.0, ParameterError, r'gain.k = 0.0 refused: must be float in \(0, 10\]'),
    (GAIN, 10.5, ParameterError, 'refused'),
    (GAIN, math.nan, ParameterError, 'finite'),
    (GAIN, True, ParameterTypeError, 'found bool'),
    (GAIN, '1', ParameterTypeError, 'found str'),
    (COUNT, 2.0, ParameterTypeError, 'integer'),
    (COUNT, 6, ParameterError, r'\[1, 5\]'),
    (MODE, 'c', ParameterError, "one of 'a', 'b'"),
    (POLES, [1.0, 200.0], ParameterError, r'gain.poles\[1\] = 200.0'),
    (POLES, 1.0, ParameterTypeError, 'list of floats'),
    (ON, 1, ParameterTypeError, 'bool')])
def test_validate_value_refuses_with_name_value_and_rule(spec, value, error, text):
    with pytest.raises(error, match=text):
        validate_value(spec, value)


def test_set_option_reads_yaml_and_names_unknown_parameters():
    assert parse_set_option('gain.k=1e-3', TABLE) == ('gain.k', 1e-3)
    assert parse_set_option('gain.k=5e0', TABLE) == ('gain.k', 5.0)  # YAML 1.1: a string
    assert parse_set_option('gain.poles=[-1, 2]', TABLE) == ('gain.poles', [-1.0, 2.0])
    assert parse_set_option('gain.on=false', TABLE) == ('gain.on', False)
    with pytest.raises(ParameterError, match='expected NAME=VALUE'):
        parse_set_option('gain.k', TABLE)
    with pytest.raises(ParameterError, match="unknown parameter 'gain.x'; known: gain.count"):
        parse_set_option('gain.x=1', TABLE)
    with pytest.raises(ParameterError, match='not valid YAML'):
        parse_set_option('gain.poles=[1,', TABLE)


def test_precedence_defaults_file_scenario_set(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n    wall: {stiffness: 40.0, damping: 4.0}\n'
                    '    impedance.mass: 1.0\n'
                    'flexlink_plant:\n  ros__parameters:\n    wall.damping: 2.0\n')
    values = resolve_parameters(WALL_SPECS, params_file=path, node_names=('flexlink_plant',),
                                scenario={'wall.position': 0.2, 'not.mine': 1},
                                sets=['wall.stiffness=50.0'])
    assert values == {'wall.position': 0.2, 'wall.stiffness': 50.0, 'wall.damping': 2.0,
                      'wall.enabled': True}
    with pytest.raises(ParameterError, match='scenario: wall.damping = -9'):
        resolve_parameters(WALL_SPECS, scenario={'wall.damping': -9})


def test_parameter_file_refuses_unknown_keys_of_a_node_section(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text('/flexlink_plant:\n  ros__parameters:\n    wall.bogus: 1\n')
    with pytest.raises(ParameterError, match="'/flexlink_plant': unknown parameter 'wall.bogus'"):
        load_params_file(path, ('flexlink_plant',), WALL_SPECS)
    path.write_text('flexlink_plant: 3\n')
    with pytest.raises(ParameterError, match='must be a mapping holding ros__parameters'):
        load_params_file(path, ('flexlink_plant',), WALL_SPECS)


def test_flatten_nested_mapping():
    assert flatten_parameters({'a': {'b': 1, 'c': {'d': 2}}, 'e': 3}) == {'a.b': 1, 'a.c.d': 2,
                                                                          'e': 3}


def test_table_refuses_duplicates_and_foreign_prefixes():
    with pytest.raises(ValueError, match='declared twice'):
        ParamTable((GAIN, GAIN))
    with pytest.raises(ValueError, match='lacks the prefix'):
        ParamTable((GAIN,), prefix='beam.')
    assert TABLE.field('gain.poles') == 'poles' and 'gain.k' in TABLE and len(TABLE) == 5
    assert TABLE.validate({'gain.k': 1, 'else': 0})['gain.k'] == 1.0


def test_typed_settings_validate_on_construction():
    gains = Gains.defaults(poles=[1.0, -2.0])
    assert gains.poles == (1.0, -2.0)  # lists stored as tuples
    assert gains.as_values()['gain.poles'] == [1.0, -2.0]
    assert Gains.from_values({'gain.count': 4, 'unrelated': 1}).count == 4
    with pytest.raises(ParameterError, match='gain.k'):
        gains.replace(k=-1.0)
    with pytest.raises(ParameterError, match='needs gain.on'):
        Gains.defaults(count=5, on=False)
    with pytest.raises(TypeError, match='differ from its parameter table'):
        @typed_settings(TABLE)
        class Missing:
            k: float


def test_markdown_table_has_one_row_per_spec():
    text = markdown_table(TABLE)
    lines = text.splitlines()
    assert len(lines) == 2 + len(TABLE)
    assert lines[2].startswith('| `gain.k` | 2 | 1/s | float in (0, 10] |')
    assert lines[5].startswith('| `gain.poles` | [] |')
    assert '| false |' not in markdown_table((ON,), live_column=False)

"""Tests of the controller's parameter table and ControllerSettings (design/settings.py)."""

import pytest

from flexlink_impedance_controller.design.settings import (
    check_plant_modes, CONTROLLER_SPECS, ControllerSettings, NO_EXPLICIT_POLES)
from flexlink_msgs_py.params import ParameterError


def test_specs_have_the_contract_names_and_defaults():
    by_name = {spec.name: spec for spec in CONTROLLER_SPECS}
    expected = {'impedance.mass': 0.06, 'impedance.damping': 2.1, 'impedance.stiffness': 16.0,
                'impedance.bandwidth': 15.0, 'vibration.alpha': 50.0, 'vibration.poles': [0.0],
                'reaching.k': 0.2, 'reaching.alpha': 1000.0, 'reaching.beta': 500.0,
                'reaching.boundary_layer': 0.01, 'design.modes': 2, 'control.period': 0.001,
                'validation.contact_stiffness': [100.0, 1000.0], 'validation.strict': True}
    assert {name: by_name[name].default for name in expected} == expected
    assert all(spec.description for spec in CONTROLLER_SPECS)


@pytest.mark.parametrize('name, value, rule', [
    ('impedance.mass', 0.0, '[1e-06, 10000]'),
    ('impedance.damping', -1.0, '[0, 1e+06]'),
    ('design.modes', 11, '[0, 10]'),
    ('control.period', 0.0, '[1e-06, 1]'),
    ('reaching.boundary_layer', 0.0, '[1e-09, 1000]'),
])
def test_settings_refuse_values_naming_parameter_and_rule(name, value, rule):
    with pytest.raises(ParameterError) as info:
        ControllerSettings.from_values({name: value})
    assert name in str(info.value)
    assert rule in str(info.value)


def test_settings_refuse_wrong_number_of_vibration_poles():
    with pytest.raises(ParameterError, match='vibration.poles.*expected 4 numbers'):
        ControllerSettings.from_values({'vibration.poles': [-1.0, 4.0]})


def test_fields_are_the_parameters_with_underscores():
    settings = ControllerSettings.from_values({'impedance.mass': 0.5, 'design.modes': 3,
                                               'validation.contact_stiffness': [7.0]})
    assert settings.impedance_mass == 0.5
    assert settings.design_modes == 3
    assert tuple(settings.validation_contact_stiffness) == (7.0,)
    assert settings.impedance_damping == 2.1  # untouched: the table's default


@pytest.mark.parametrize('poles, explicit', [
    (list(NO_EXPLICIT_POLES), ()),
    ([], ()),
    ([-1.0, 2.0, -3.0, 4.0], (-1.0, 2.0, -3.0, 4.0)),
])
def test_explicit_vibration_poles_reads_zero_as_none(poles, explicit):
    settings = ControllerSettings.from_values({'vibration.poles': poles})
    assert tuple(settings.explicit_vibration_poles) == explicit


def test_a_plant_with_fewer_modes_than_the_design_is_refused():
    check_plant_modes(2, 2)
    check_plant_modes(4, 2)
    with pytest.raises(ParameterError, match=r'plant.modes = 1 refused: must be >= '
                                             r'design.modes = 2'):
        check_plant_modes(1, 2)

"""The beam, wall and plant parameter tables and PlantSettings (flexlink_plant/params.py)."""

import pytest

from flexlink_msgs_py.params import ParameterError
from flexlink_plant.model import BeamParameters, PAPER_BEAM
from flexlink_plant.params import (
    BEAM_SPECS, Clock, MAX_MODES, PLANT_OWN_TABLE, PLANT_SPECS, PlantSettings, RealtimeFallback,
    SHARED_SPECS, SIMULATED_PLANT_SPECS, WALL_SPECS)


def test_plant_tables_share_one_declaration_of_each_parameter():
    names = [spec.name for spec in PLANT_SPECS]
    assert len(names) == len(set(names))
    assert set(BEAM_SPECS) | set(WALL_SPECS) | set(PLANT_OWN_TABLE) == set(PLANT_SPECS)
    assert set(SHARED_SPECS) <= set(PLANT_SPECS)
    by_name = {spec.name: spec for spec in PLANT_SPECS}
    assert by_name['plant.clock'].choices == tuple(c.value for c in Clock)
    assert by_name['realtime.fallback'].choices == tuple(f.value for f in RealtimeFallback)


def test_plant_settings_check_the_sampling_grid():
    settings = PlantSettings.defaults()
    assert settings.plant_clock == Clock.LOCKSTEP.value
    assert PlantSettings.defaults(plant_step=0.0005, control_period=0.001).plant_step == 0.0005
    with pytest.raises(ValueError):
        PlantSettings.defaults(plant_step=0.0003, control_period=0.001)


def test_the_plant_node_declares_beam_plant_wall_then_the_rest():
    names = [spec.name for spec in PLANT_SPECS]
    assert names[:11] == ['beam.length', 'beam.youngs_modulus', 'beam.area_moment',
                          'beam.mass_per_length', 'beam.tip_mass', 'beam.hub_inertia',
                          'beam.damping', 'plant.modes', 'plant.step', 'plant.clock',
                          'plant.duration']
    assert names[11:15] == ['wall.position', 'wall.stiffness', 'wall.damping', 'wall.enabled']
    assert names[15:17] == ['control.period', 'control.delay_steps']
    assert len(names) == len(BEAM_SPECS) + len(WALL_SPECS) + len(PLANT_OWN_TABLE.specs)


def test_the_default_beam_is_the_papers():
    assert BeamParameters.from_values({}) == PAPER_BEAM
    assert {spec.name: spec.default for spec in BEAM_SPECS} == {
        'beam.length': 0.9, 'beam.youngs_modulus': 2.06e11, 'beam.area_moment': 1.41e-11,
        'beam.mass_per_length': 0.405, 'beam.tip_mass': 0.66, 'beam.hub_inertia': 0.2,
        'beam.damping': 1.2e-4}


def test_only_the_link_may_be_simulated_otherwise_and_is_fixed_at_start():
    assert [spec.name for spec in SIMULATED_PLANT_SPECS] == \
        [spec.name for spec in BEAM_SPECS] + ['plant.modes']
    assert all(spec.read_only for spec in SIMULATED_PLANT_SPECS)
    assert not any(spec.read_only for spec in WALL_SPECS)  # a scenario moves the wall


def test_plant_settings_defaults():
    settings = PlantSettings.defaults()
    assert (settings.plant_modes, settings.plant_step, settings.control_period,
            settings.control_delay_steps) == (4, 0.001, 0.001, 0)
    assert settings.realtime_fallback == RealtimeFallback.HOLD.value
    assert (settings.marker_period, settings.sync_recorder_window) == (0.02, 0)


@pytest.mark.parametrize('name, value, rule', [
    ('plant.modes', MAX_MODES + 1, f'[0, {MAX_MODES}]'),
    ('plant.step', 0.5, '[1e-06, 0.1]'),
    ('control.delay_steps', 2, '[0, 1]'),
    ('plant.clock', 'wallclock', 'lockstep'),
])
def test_plant_settings_refuse_values_naming_the_rule(name, value, rule):
    with pytest.raises(ParameterError) as info:
        PlantSettings.from_values({name: value})
    assert name in str(info.value) and rule in str(info.value)

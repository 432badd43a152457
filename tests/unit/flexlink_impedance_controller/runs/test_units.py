"""The unit of every series of a run (``runs/units.py``)."""

from flexlink_impedance_controller.runs.data import SERIES
from flexlink_impedance_controller.runs.units import UNITS


def test_every_series_and_the_modes_have_a_unit():
    missing = [name for name in (*SERIES, 'q', 'q_dot') if not UNITS.get(name)]
    assert missing == []


def test_the_units_are_the_si_ones_of_the_model():
    # docs/plant.md: the mass-normalised modal coordinates are in m kg^0.5.
    assert (UNITS['x'], UNITS['force'], UNITS['u'], UNITS['q']) == ('m', 'N', 'rad/s^2',
                                                                    'm kg^0.5')
    assert UNITS['q_dot'] == UNITS['q'] + '/s' and UNITS['x_dot'] == UNITS['x'] + '/s'

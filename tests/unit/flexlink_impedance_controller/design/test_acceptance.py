"""Tests of check_design, the acceptance policy of a design (design/acceptance.py)."""

import pytest

from flexlink_impedance_controller.design.acceptance import check_design
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_plant.model import ModalModel, PAPER_BEAM

CONTACT = {'impedance.damping': 1.8, 'impedance.stiffness': 12.5}


@pytest.fixture(scope='module')
def plant4():
    return ModalModel(PAPER_BEAM, 4)


def test_check_design_refuses_unstable_sampled_free_loop(plant4):
    settings = ControllerSettings.from_values({'control.period': 0.002})
    with pytest.raises(DesignError) as info:
        check_design(PAPER_BEAM, settings, plant4)
    message = str(info.value)
    assert 'free-motion' in message and 'spectral radius 1.03' in message
    assert 'eigenvalue -1.03' in message


def test_check_design_contact_instability_strict_and_lenient(plant4):
    values = dict(CONTACT, **{'validation.contact_stiffness': [100.0, 1e4]})
    with pytest.raises(DesignError, match='k_e = 10000 N/m.*spectral radius'):
        check_design(PAPER_BEAM, ControllerSettings.from_values(values), plant4)
    values['validation.strict'] = False
    design, analysis, warnings = check_design(PAPER_BEAM, ControllerSettings.from_values(values),
                                              plant4)
    assert len(warnings) == 1 and 'k_e = 10000' in warnings[0]
    assert [r.stable for r in analysis.closed_loop] == [True, True, False]


def test_design_check_refuses_an_unstable_delayed_loop_naming_the_delay(plant4):
    settings = ControllerSettings.defaults(control_delay_steps=1, control_period=0.002)
    with pytest.raises(DesignError, match=r'control.period = 0.002 s with '
                                          r'control.delay_steps = 1: spectral radius'):
        check_design(PAPER_BEAM, settings, plant4)

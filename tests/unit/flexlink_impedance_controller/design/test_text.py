"""Tests of the design's JSON-ready dicts and text (design/text.py)."""

import json

import numpy as np
import pytest

from flexlink_impedance_controller.design.closed_loop import analyze_design
from flexlink_impedance_controller.design.limits import impedance_limit, tip_zeros
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.design.surface import design_surface
from flexlink_impedance_controller.design.text import (
    analysis_to_dict, format_analysis, format_complex, format_limits, format_radius,
    limits_to_dict)
from flexlink_plant.model import ModalModel, PAPER_BEAM


@pytest.fixture(scope='module')
def plant4():
    return ModalModel(PAPER_BEAM, 4)


def test_analysis_dict_and_text(plant4):
    analysis = analyze_design(design_surface(PAPER_BEAM, ControllerSettings.defaults()), plant4)
    data = json.loads(json.dumps(analysis_to_dict(analysis)))
    for key in ('sliding_surface', 'cb', 'requested_poles', 'sliding_poles', 'closed_loop',
                'impedance_error_max'):
        assert key in data
    assert len(data['sliding_surface']) == 7
    assert all(len(p) == 2 for p in data['sliding_poles'])
    assert set(data['closed_loop'][0]) >= {'contact_stiffness', 'continuous_max_real',
                                           'sampled_spectral_radius', 'stable'}
    assert data['closed_loop'][0]['contact_stiffness'] == 0.0
    assert data['impedance_error_max'] > 0.0
    text = format_analysis(analysis)
    assert 'C B = 0.795' in text and 'free motion' in text


@pytest.mark.parametrize('value, text', [
    (1.5, '1.5'),
    (-2.0 + 0.0j, '-2'),
    (1.0 + 2.0j, '1 + 2j'),
    (-0.5 - 1234567.0j, '-0.5 - 1.23457e+06j'),
    (1.0 / 3.0 + 1.0j / 3.0, '0.333333 + 0.333333j'),
])
def test_complex_numbers_as_text(value, text):
    assert format_complex(value) == text


@pytest.mark.parametrize('value, text', [
    (1.0000004, '1.000000'), (1.0234567, '1.023457'), (0.5, '0.500000'),
    (2.5e7, '2.5e+07'),
])
def test_a_spectral_radius_shows_six_decimals_near_one(value, text):
    assert format_radius(value) == text


def test_limits_dict_carries_the_zeros_and_walls_and_reads_as_text(plant4):
    settings = ControllerSettings.defaults()
    design = design_surface(PAPER_BEAM, settings)
    limits = json.loads(json.dumps(limits_to_dict(design, plant4, (0.0, 100.0, 1000.0))))
    design_zeros = tip_zeros(design.model)
    np.testing.assert_allclose([complex(*p) for p in limits['tip_zeros']], design_zeros,
                               rtol=1e-12)
    assert [complex(*p) for p in limits['non_minimum_phase_zeros']] == \
        [z for z in design_zeros if z.real > 0.0]
    assert len(limits['non_minimum_phase_zeros']) >= 1
    np.testing.assert_allclose([complex(*p) for p in limits['plant_tip_zeros']],
                               tip_zeros(plant4), rtol=1e-12)
    # the wall of 0 N/m is no contact: skipped
    assert [m['contact_stiffness'] for m in limits['contact_modes']] == [100.0, 1000.0]
    expected = impedance_limit(settings, plant4)
    assert [e['pinned_error'] for e in limits['impedance_limit']] == \
        [e['pinned_error'] for e in expected]
    text = format_limits(limits)
    assert 'non-minimum-phase: ' + format_complex(complex(*limits['non_minimum_phase_zeros'][0])) \
        in text
    assert 'contact mode, k_e = 100 N/m' in text and 'contact mode, k_e = 1000 N/m' in text
    assert f'{expected[0]["pinned_error"]:.4g}' in text

"""Tests of the linearised loop with the full plant and the realised impedance
(design/closed_loop.py)."""

import numpy as np
import pytest

from flexlink_impedance_controller.design.closed_loop import (
    analyze_design, closed_loop_matrices, impedance_error_peak, realised_impedance)
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.design.surface import design_surface
from flexlink_plant.model import ModalModel, PAPER_BEAM

CONTACT = {'impedance.damping': 1.8, 'impedance.stiffness': 12.5}


@pytest.fixture(scope='module')
def plant4():
    return ModalModel(PAPER_BEAM, 4)


@pytest.mark.parametrize('gains', [{}, CONTACT])
def test_paper_gains_stable_at_1ms_unstable_at_2ms(plant4, gains):
    for period, stable in ((0.001, True), (0.002, False)):
        settings = ControllerSettings.from_values(dict(gains, **{'control.period': period}))
        analysis = analyze_design(design_surface(PAPER_BEAM, settings), plant4, (100.0, 1000.0))
        assert [r.contact_stiffness for r in analysis.closed_loop] == [0.0, 100.0, 1000.0]
        for result in analysis.closed_loop:
            assert result.stable is stable
            assert (result.sampled_spectral_radius < 1.0) is stable
            # The continuous loop is stable in both cases: only sampling breaks it.
            assert result.continuous_max_real < 0.0


def test_impedance_peak_is_found_with_its_frequency():
    plant = ModalModel(PAPER_BEAM, 4)
    design = design_surface(PAPER_BEAM, ControllerSettings.from_values({}))
    peak = impedance_error_peak(design, plant)
    assert peak.maximum >= 47.4
    assert 4.0 < peak.frequency < 4.01
    # independent: a fine grid around the first mode, one linear solve per frequency
    parts = closed_loop_matrices(design, plant, 0.0)
    A, B, Ce = parts['A'], parts['B_ext'], parts['C_e']
    omegas = np.linspace(3.995, 4.010, 3001)
    realised = np.array([Ce @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B)
                         for w in omegas])
    target = -1.0 / (0.06 * (1j * omegas) ** 2 + 2.1j * omegas + 16.0)
    error = np.abs(realised - target) / np.abs(target)
    assert peak.maximum == pytest.approx(error.max(), rel=1e-6)
    assert peak.frequency == pytest.approx(omegas[np.argmax(error)], abs=1e-5)
    coarse = np.geomspace(0.015, 15.0, 400)
    g, t = realised_impedance(design, plant, coarse)
    assert np.max(np.abs(g - t) / np.abs(t)) < 44.0  # the old 400-point answer misses it

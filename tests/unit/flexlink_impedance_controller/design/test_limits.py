"""Tests of the zeros u -> tip, the contact mode and the pinned impedance error
(design/limits.py)."""

import math

import numpy as np
import pytest

from flexlink_impedance_controller.design.closed_loop import closed_loop_matrices
from flexlink_impedance_controller.design.limits import contact_mode, impedance_limit, tip_zeros
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.design.surface import design_surface
from flexlink_plant.model import ModalModel, PAPER_BEAM


def test_zeros_contact_mode_and_pinned_error():
    model = ModalModel(PAPER_BEAM, 2)
    zeros = tip_zeros(model)
    # independent: numerator of X/U = l/s^2 - sum phi_i b_i/(s^2 + 2 zeta_i omega_i s + w_i^2)
    den = [np.array([1.0, 2 * z * w, w * w]) for z, w in zip(model.zeta, model.omega)]
    num = PAPER_BEAM.length * np.polymul(den[0], den[1])
    for i in range(2):
        num = np.polysub(num, model.phi_tip[i] * model.b[i]
                         * np.polymul([1.0, 0.0, 0.0], den[1 - i]))
    np.testing.assert_allclose(np.sort_complex(zeros), np.sort_complex(np.roots(num)),
                               rtol=1e-8)
    assert np.sum(zeros.real > 0) == 2
    mode = contact_mode(ModalModel(PAPER_BEAM, 4), 10000.0)
    # a stiff wall: the tip mass (plus a share of the beam) on the wall spring
    assert 0.66 < mode['effective_mass'] < 0.8
    assert mode['frequency'] == pytest.approx(math.sqrt(1e4 / mode['effective_mass']),
                                              rel=0.05)
    limits = impedance_limit(ControllerSettings.from_values({}), ModalModel(PAPER_BEAM, 4))
    assert limits[0]['zero'].real == pytest.approx(37.07, abs=0.01)
    assert 0.8 < limits[0]['pinned_error'] < 0.85


def test_closed_loop_error_at_the_zero_is_pinned_whatever_the_poles():
    plant = ModalModel(PAPER_BEAM, 4)
    pinned = impedance_limit(ControllerSettings.from_values({}), plant)[0]
    z = pinned['zero'].real
    for poles in ([], [-2.4233, 6.9636, -10.067, 3.3763], [-1.0, 1.0, -20.0, 30.0]):
        values = {'vibration.poles': poles} if poles else {}
        design = design_surface(PAPER_BEAM, ControllerSettings.from_values(values))
        parts = closed_loop_matrices(design, plant, 0.0)
        A, B, Ce = parts['A'], parts['B_ext'], parts['C_e']
        g = Ce @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B)
        assert abs(-(0.06 * z * z + 2.1 * z + 16.0) * g - 1.0) == pytest.approx(
            pinned['pinned_error'], rel=1e-9)

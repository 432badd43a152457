"""Tests of single-input pole placement (design/placement.py)."""

import numpy as np
import pytest

from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.placement import place_single_input


def test_unplaceable_sets_are_refused_with_the_reason():
    A = np.diag([-1.0, -2.0])
    b = np.array([1.0, 0.0])  # mode -2 uncontrollable
    with pytest.raises(DesignError, match='uncontrollable'):
        place_single_input(A, b, [-3.0, -4.0])
    F, obtained = place_single_input(A, b, [-3.0, -2.0])
    assert np.allclose(np.sort(obtained.real), [-3.0, -2.0])
    with pytest.raises(DesignError, match='conjugate'):
        place_single_input(np.zeros((2, 2)) + np.diag([1.0], 1), [0.0, 1.0], [-1 + 1j, -2 + 1j])
    with pytest.raises(DesignError, match='expected 2 poles'):
        place_single_input(np.diag([1.0], 1), [0.0, 1.0], [-1.0, -2.0, -3.0])


def test_double_integrator_gain_is_the_hand_computed_one():
    # A - b F = [[0, 1], [-F0, -F1]]: char. polynomial s^2 + F1 s + F0 = (s + 1)(s + 2).
    F, obtained = place_single_input([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0], [-1.0, -2.0])
    np.testing.assert_allclose(F, [2.0, 3.0], rtol=1e-12)
    np.testing.assert_allclose(np.sort(obtained.real), [-2.0, -1.0], rtol=1e-12)


def test_repeated_and_complex_poles_are_placed():
    # a chain of three integrators: eig(A - b F) are the roots of s^3 + F2 s^2 + F1 s + F0
    A = np.diag([1.0, 1.0], 1)
    b = np.array([0.0, 0.0, 1.0])
    for poles in ([-2.0, -2.0, -5.0], [-1.0 + 3.0j, -1.0 - 3.0j, -4.0]):
        F, obtained = place_single_input(A, b, poles)
        np.testing.assert_allclose(F[::-1], np.real(np.poly(poles))[1:], rtol=1e-9)
        np.testing.assert_allclose(np.sort_complex(obtained), np.sort_complex(poles),
                                   rtol=1e-6)


def test_a_non_square_a_or_a_wrong_b_is_a_value_error():
    with pytest.raises(ValueError, match='square'):
        place_single_input(np.zeros((2, 3)), [1.0, 0.0], [-1.0, -2.0])
    with pytest.raises(ValueError, match=r'b must have shape \(2,\)'):
        place_single_input(np.zeros((2, 2)), [1.0, 0.0, 0.0], [-1.0, -2.0])

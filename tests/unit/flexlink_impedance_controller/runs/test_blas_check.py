"""Tests of runs.blas_check: whether numba's products are NumPy's, bit for bit."""

import numpy as np
import pytest

from support.scenario_files import SCENARIO_DIR
from flexlink_impedance_controller.runs import blas_check
from flexlink_impedance_controller.runs.blas_check import blas_agrees, dots_agree
from flexlink_impedance_controller.runs.compiled_engine import build_run
from flexlink_impedance_controller.scenario.schema import load_scenario


@pytest.fixture(scope='module')
def case_a():
    return load_scenario(SCENARIO_DIR / 'case_a.yaml')


def test_compiled_products_agree_with_numpy(case_a):
    """The premise of bit-identity on this machine: numba's np.dot equals NumPy's @."""
    setup = build_run(case_a)
    data = setup.plant.stepping_data()
    assert blas_agrees(*data.stacked, data.measure_rows, setup.controller.law.compiled_form().rows)
    lqr = build_run(case_a, ['controller.law=lqr_impedance', 'validation.strict=false'])
    assert dots_agree(lqr.controller.law.compiled_form().rows[0])


def test_the_answer_is_kept_per_shape_and_a_disagreement_is_false(monkeypatch):
    monkeypatch.setattr(blas_check, '_BLAS_CHECKED', {})
    rng = np.random.default_rng(5)
    agreeing, differing = rng.standard_normal((3, 7)), rng.standard_normal((5, 7))
    assert blas_agrees(agreeing) is True
    assert list(blas_check._BLAS_CHECKED) == [(3, 7)]
    # Products one unit in the last place off: the check says no, for that shape only.
    compiled = blas_check._compiled_products
    monkeypatch.setattr(blas_check, '_compiled_products',
                        lambda matrix, vectors: np.nextafter(compiled(matrix, vectors), np.inf))
    assert blas_agrees(differing) is False
    assert blas_agrees(agreeing, differing) is False
    assert blas_agrees(agreeing) is True  # kept from the first check, not computed again
    assert blas_check._BLAS_CHECKED == {(3, 7): True, (5, 7): False}
    monkeypatch.setattr(blas_check, '_compiled_products', compiled)
    assert blas_agrees(differing) is False  # once per process and shape


def test_the_dot_check_is_kept_per_length_and_a_disagreement_is_false(monkeypatch):
    monkeypatch.setattr(blas_check, '_DOTS_CHECKED', {})
    rng = np.random.default_rng(6)
    agreeing, differing = rng.standard_normal(10), rng.standard_normal(4)
    assert dots_agree(agreeing) is True
    # Dot products one unit in the last place off: no, for that length only.
    compiled = blas_check._compiled_dots
    monkeypatch.setattr(blas_check, '_compiled_dots',
                        lambda row, vectors: np.nextafter(compiled(row, vectors), np.inf))
    assert dots_agree(differing) is False
    assert dots_agree(agreeing) is True  # kept from the first check
    assert blas_check._DOTS_CHECKED == {10: True, 4: False}
    assert dots_agree() is True  # nothing to check (a law without a dot product)

"""Modal model of the clamped link with a tip mass (``docs/plant.md``, "The link", "Modes")."""

import dataclasses
import math

import numpy as np
import pytest

from flexlink_plant.model import (
    BeamParameters, frequency_equation, frequency_roots, ModalModel, PAPER_BEAM)

CANTILEVER_ROOTS = [1.87510407, 4.69409113, 7.85475744, 10.99554073]
PAPER_LAMBDA = [1.10025, 3.98797, 7.10606, 10.23643]
PAPER_OMEGA = [4.0023, 52.582, 166.95, 346.44]

PARAMETER_SETS = [
    PAPER_BEAM,
    dataclasses.replace(PAPER_BEAM, tip_mass=0.0),
    dataclasses.replace(PAPER_BEAM, tip_mass=20.0, length=1.7),
    dataclasses.replace(PAPER_BEAM, tip_mass=0.001, mass_per_length=3.0),
]


def test_cantilever_roots_without_tip_mass():
    roots = frequency_roots(10, 0.0)
    np.testing.assert_allclose(roots[:4], CANTILEVER_ROOTS, atol=1e-8)
    # Higher cantilever roots tend to (2 i - 1) pi / 2.
    asymptote = (2 * np.arange(5, 11) - 1) * math.pi / 2
    np.testing.assert_allclose(roots[4:], asymptote, atol=1e-6)


def test_paper_frequencies():
    model = ModalModel(PAPER_BEAM, 4)
    np.testing.assert_allclose(model.lam, PAPER_LAMBDA, atol=5e-6)
    np.testing.assert_allclose(model.omega, PAPER_OMEGA, rtol=2e-5)
    np.testing.assert_allclose(model.zeta, PAPER_BEAM.damping * model.omega / 2)


@pytest.mark.parametrize('beam', PARAMETER_SETS)
def test_roots_solve_the_equation_once_each(beam):
    roots = frequency_roots(10, beam.mass_ratio)
    assert np.all(np.diff(roots) > 1.0)
    residual = frequency_equation(roots, beam.mass_ratio)
    assert np.max(np.abs(residual)) < 1e-10
    # Sign changes of the equation on a fine grid: exactly one per root found.
    grid = np.linspace(1e-6, roots[-1] + 0.5, 400001)
    values = frequency_equation(grid, beam.mass_ratio)
    assert np.count_nonzero(np.diff(np.sign(values))) == 10


@pytest.mark.parametrize('beam', PARAMETER_SETS)
def test_shapes_are_orthonormal_under_mass_and_stiffness(beam):
    model = ModalModel(beam, 10)
    np.testing.assert_allclose(model.mass_inner_products(), np.eye(10), atol=1e-8)
    stiffness = model.stiffness_inner_products() / model.omega[:, None] / model.omega[None, :]
    np.testing.assert_allclose(stiffness, np.eye(10), atol=1e-8)


@pytest.mark.parametrize('beam', PARAMETER_SETS)
def test_boundary_conditions(beam):
    model = ModalModel(beam, 6)
    np.testing.assert_allclose(model.shapes([0.0])[:, 0], 0.0, atol=1e-12)
    # Clamped: phi(0) = phi'(0) = 0, so phi grows like x^2 near the hub.
    h = 1e-4 * beam.length
    ratio = model.shapes([2 * h])[:, 0] / model.shapes([h])[:, 0]
    np.testing.assert_allclose(ratio, 4.0, rtol=1e-2)
    np.testing.assert_allclose(model.phi_tip, model.shapes([beam.length])[:, 0])


@pytest.mark.parametrize('beam', [PAPER_BEAM, PARAMETER_SETS[2]])
def test_convergence_checks(beam):
    previous = None
    for n in range(1, 11):
        checks = ModalModel(beam, n).convergence_checks()
        if previous is not None:
            assert abs(checks['k_t']) < abs(previous['k_t'])
            assert (abs(checks['sum_phi_tip_sq'] - checks['inverse_tip_mass'])
                    < abs(previous['sum_phi_tip_sq'] - previous['inverse_tip_mass']))
        previous = checks
    assert abs(previous['k_t']) < 1e-4 * beam.length
    assert previous['sum_phi_tip_sq'] == pytest.approx(1 / beam.tip_mass, rel=2e-2)
    assert previous['static_compliance'] == pytest.approx(previous['static_compliance_exact'],
                                                          rel=1e-6)


def test_truncation_residual_alternates_in_sign_for_the_paper_set():
    signs = [np.sign(ModalModel(PAPER_BEAM, n).k_t) for n in range(1, 9)]
    assert all(a == -b for a, b in zip(signs, signs[1:])), signs


def test_hub_coupling_completeness():
    # Completeness of the modes for the rigid rotation x: sum b_i^2 -> int rho x^2 + M_t l^2.
    beam = PAPER_BEAM
    exact = beam.mass_per_length * beam.length ** 3 / 3 + beam.tip_mass * beam.length ** 2
    errors = [exact - float(ModalModel(beam, n).b @ ModalModel(beam, n).b)
              for n in (2, 4, 10)]
    assert errors[0] > errors[1] > errors[2] > 0.0
    assert errors[2] < 2e-5 * exact


def test_rigid_link():
    model = ModalModel(PAPER_BEAM, 0)
    assert model.k_t == PAPER_BEAM.length
    assert model.a == 0.0
    assert model.hub_torque([], [], 2.0, 0.5) == pytest.approx(
        PAPER_BEAM.total_inertia * 2.0 + PAPER_BEAM.length * 0.5)


def test_hub_torque_matches_energy_rate():
    # tau theta' is the power the hub delivers: check on a held state.
    model = ModalModel(PAPER_BEAM, 3)
    q = np.array([0.01, -0.002, 0.0005])
    q_dot = np.array([0.1, 0.03, -0.01])
    tau = model.hub_torque(q, q_dot, 1.5, 0.0)
    q_ddot = model.modal_accelerations(q, q_dot, 1.5, 0.0)
    assert tau == pytest.approx(PAPER_BEAM.total_inertia * 1.5 + model.b @ q_ddot)


@pytest.mark.parametrize('n_modes, error', [(11, ValueError), (-1, ValueError),
                                            (2.5, TypeError), (True, TypeError)])
def test_bad_mode_counts(n_modes, error):
    with pytest.raises(error, match='modes'):
        ModalModel(PAPER_BEAM, n_modes)


@pytest.mark.parametrize('field, value', [('length', -1.0), ('tip_mass', -0.1),
                                          ('damping', math.nan), ('area_moment', 0.0)])
def test_bad_beam_parameters(field, value):
    with pytest.raises(ValueError, match=field):
        BeamParameters.defaults(**{field: value})


def test_deflection_shape_input_checked():
    model = ModalModel(PAPER_BEAM, 2)
    with pytest.raises(ValueError, match=r'shape \(2,\)'):
        model.deflection([1.0, 2.0, 3.0], [0.1])


def test_one_state_space_gives_the_modal_equations():
    model = ModalModel(PAPER_BEAM, 3)
    ss = model.state_space()
    rng = np.random.default_rng(3)
    q, q_dot = rng.standard_normal(3), rng.standard_normal(3)
    theta, theta_dot, u, force = 0.2, -0.4, 1.5, 0.7
    z = np.concatenate(([theta], q, [theta_dot], q_dot))
    rate = ss.A @ z + ss.B * u + ss.G * force
    np.testing.assert_allclose(rate[:4], z[4:])
    assert rate[4] == u
    np.testing.assert_allclose(rate[5:], model.modal_accelerations(q, q_dot, u, force),
                               rtol=1e-13)
    assert ss.hx @ z == pytest.approx(model.tip_position(theta, q), rel=1e-15)
    # the interleaved order is an exact permutation of the same system
    order = model.interleaved_order()
    assert list(order) == [0, 4, 1, 5, 2, 6, 3, 7]
    inter = ss.permuted(order)
    np.testing.assert_array_equal(inter.A @ z[order], (ss.A @ z)[order])
    np.testing.assert_array_equal(inter.hv, ss.hv[order])
    with pytest.raises(ValueError, match='permutation'):
        ss.permuted([0, 0, 1, 2, 3, 4, 5, 6])
    # a copy: changing it leaves the model's state space alone
    ss.A[0, 0] = 99.0
    assert model.state_space().A[0, 0] == 0.0


def test_hub_torque_row_is_the_modal_formula():
    model = ModalModel(PAPER_BEAM, 4)
    row, force_gain = model.hub_torque_row()
    q, q_dot, u, force = np.full(4, 0.01), np.full(4, -0.02), 2.0, 0.3
    z = np.concatenate(([0.1], q, [0.5], q_dot))
    q_ddot = model.modal_accelerations(q, q_dot, u, force)
    expected = PAPER_BEAM.total_inertia * u + model.b @ q_ddot + PAPER_BEAM.length * force
    assert row @ np.concatenate((z, [u, 1.0])) + force_gain * force == pytest.approx(
        expected, rel=1e-12)
    assert model.hub_torque(q, q_dot, u, force) == pytest.approx(expected, rel=1e-12)


def test_modal_model_is_built_once_per_beam_and_mode_count():
    from flexlink_plant.model import modal_model
    shared = modal_model(PAPER_BEAM, 4)
    assert modal_model(dataclasses.replace(PAPER_BEAM), 4) is shared  # equal beams share
    assert modal_model(PAPER_BEAM, 3) is not shared
    fresh = ModalModel(PAPER_BEAM, 4)
    for name in ('omega', 'zeta', 'phi_tip', 'b'):
        assert getattr(shared, name).tolist() == getattr(fresh, name).tolist()

"""The LQR impedance baseline (``lqr_impedance``, docs/baseline-lqr.md).

Its gains solve the Riccati equation of the augmented sampled plant, its linear form gives the
law's own commands, the sampled-loop check finds it stable against the three walls and the
+/-10 % plant corners with every scenario's gains, its live change at contact is bumpless, its
run settles at the equilibrium of eqs. 69-71, and the node graph gives the batch run.
"""

from pathlib import Path

import numpy as np
import pytest

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.design.closed_loop import interleaved_plant, plant_hold
from flexlink_impedance_controller.experiments.compare import COMPARE_WALLS
from flexlink_impedance_controller.control.law_interface import (
    Desired, load_law, Measurement, sampled_linear_loop)
from flexlink_impedance_controller.control.lqr_impedance import (
    IMPEDANCE_WEIGHT, LqrImpedanceDesign, LqrImpedanceLaw, MODE_ENERGY_WEIGHT)
from flexlink_impedance_controller.experiments.margins import plant_corners
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_plant.model import BeamParameters, modal_model

REPO = Path(__file__).resolve().parents[4]
SCENARIOS = REPO / 'scenarios'
DEFAULTS = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}
LAW = {'controller.law': 'lqr_impedance'}


def model_of(values):
    return modal_model(BeamParameters.from_values(values), int(values['plant.modes']))


def test_the_built_in_name_loads_the_law_and_the_default_check_accepts_it():
    assert load_law('lqr_impedance') is LqrImpedanceLaw
    core = ControllerCore({**DEFAULTS, **LAW})  # validation.strict: refused if unstable
    assert type(core.law) is LqrImpedanceLaw and core.needs_hub_state


def test_the_gains_solve_the_riccati_equation_of_the_augmented_sampled_plant():
    values = {**DEFAULTS, **LAW}
    model = model_of(values)
    design = LqrImpedanceDesign(values, model)
    T, K, M, C = (values['control.period'], values['impedance.stiffness'],
                  values['impedance.mass'], values['impedance.damping'])
    _, _, _, Cx, Cv = interleaved_plant(model)
    Ad, Bd = plant_hold(model, 0.0, T)
    n = Ad.shape[0]
    A = np.block([[Ad, np.zeros((n, 1))], [T * K * Cx[None, :], np.ones((1, 1))]])
    B = np.concatenate([Bd, [0.0]])[:, None]
    eps = np.concatenate([M * Cv + C * Cx, [1.0]])
    Q = IMPEDANCE_WEIGHT * np.outer(eps, eps)
    for i, omega in enumerate(model.omega):
        Q[2 + 2 * i, 2 + 2 * i] += MODE_ENERGY_WEIGHT * omega ** 2
        Q[3 + 2 * i, 3 + 2 * i] += MODE_ENERGY_WEIGHT
    gain = np.concatenate([design.k_p, [design.k_eta]])[None, :]
    # The gain is optimal: the value of the closed loop (a Lyapunov sum, solved here) is a
    # fixed point of the Riccati recursion with this gain.
    closed = A - B @ gain
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 1.0
    from scipy.linalg import solve_discrete_lyapunov
    P = solve_discrete_lyapunov(closed.T, Q + gain.T @ gain)
    optimal = (B.T @ P @ A) / (1.0 + float((B.T @ P @ B)[0, 0]))
    np.testing.assert_allclose(optimal, gain, rtol=1e-6, atol=1e-6 * np.max(np.abs(gain)))


def test_the_linear_form_gives_the_commands_of_the_law():
    values = {**DEFAULTS, **LAW}
    model = model_of(values)
    design = LqrImpedanceDesign(values, model)
    law, linear = LqrImpedanceLaw(design), LqrImpedanceLaw.linear_form(design, model)
    rng = np.random.default_rng(5)
    xi = np.zeros(1)
    for _ in range(30):
        theta, theta_dot, x, x_dot, f = rng.normal(size=5)
        q, q_dot = rng.normal(size=4), rng.normal(size=4)
        y = np.concatenate(([theta, theta_dot, x, x_dot, f], q, q_dot))
        u = law.command(Measurement(theta, theta_dot, q, q_dot, x, x_dot, f),
                        Desired(0.0, 0.0, 0.0))
        assert float(linear.C @ xi + linear.D @ y) == pytest.approx(u, rel=1e-9, abs=1e-9)
        xi = linear.A @ xi + linear.B @ y
    assert law.state()['eta'] == pytest.approx(float(xi[0] - linear.B[0] @ y), rel=1e-12)


@pytest.mark.parametrize('scenario', ['case_a.yaml', 'case_b.yaml', 'case_c_k15.yaml'])
def test_the_sampled_loop_is_stable_against_every_wall_and_plant_corner(scenario):
    parsed = load_scenario(SCENARIOS / scenario)
    free = {**DEFAULTS, **parsed.free_gains, **LAW}
    contact = {**free, **parsed.contact_gains}
    nominal = model_of(free)
    corners = [nominal] + [modal_model(BeamParameters.from_values({**free, **changes}), 4)
                           for _, changes in plant_corners(free)[1:]]
    for values, walls in ((free, (0.0,)), (contact, COMPARE_WALLS)):
        design = LqrImpedanceDesign(values, nominal)  # designed on the nominal plant
        linear = design.linear(4)
        for model in corners:
            for k_e in walls:
                phi = sampled_linear_loop(linear, model, k_e, values['control.period'])
                radius = float(np.max(np.abs(np.linalg.eigvals(phi))))
                assert 0.998 < radius < 0.99975, (scenario, k_e, radius)


def test_the_switch_at_contact_is_bumpless():
    free = {**DEFAULTS, **LAW}
    contact = {**free, 'impedance.damping': 1.8, 'impedance.stiffness': 12.5}
    model = model_of(free)
    law = LqrImpedanceLaw(LqrImpedanceDesign(free, model))
    rng = np.random.default_rng(2)
    for _ in range(20):
        m = Measurement(*rng.normal(size=2), rng.normal(size=4), rng.normal(size=4),
                        *rng.normal(size=3))
        desired = Desired(0.1, 0.05, 0.0)
        u = law.command(m, desired)
    eta_next = law._eta
    assert law.retune(LqrImpedanceDesign(contact, model)) == {'bumpless': True}
    again = LqrImpedanceLaw(law.design)
    again._eta = law._eta - (eta_next - law.state()['eta'])
    assert again.command(m, desired) == pytest.approx(u, rel=1e-12, abs=1e-12)


@pytest.mark.slow
def test_case_a_settles_at_the_equilibrium_of_eqs_69_71():
    from flexlink_impedance_controller.analysis.metrics import summarize
    result = run_batch(load_scenario(SCENARIOS / 'case_a.yaml'),
                       ['controller.law=lqr_impedance'], 25.0)
    summary = summarize(result.run)
    assert result.exit_code == 0 and summary['stability'] == 'stable' and summary['settled']
    assert summary['final_force_n'] == pytest.approx(0.02 * 12.5 * 100 / 112.5, rel=1e-4)
    assert summary['separations'] == 2

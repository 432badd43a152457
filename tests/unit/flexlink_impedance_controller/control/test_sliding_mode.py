"""Tests of the discrete-time sliding-mode law stepped with the plant (no rclpy)."""

import copy

import numpy as np
import pytest
from support.closed_loop_sim import deviation_growth, MeasuredPlant

from flexlink_impedance_controller.design.closed_loop import analyze_design
from flexlink_impedance_controller.design.surface import design_surface
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.control.sliding_mode import SlidingModeLaw
from flexlink_plant.model import ModalModel, PAPER_BEAM

CONTACT = {'impedance.damping': 1.8, 'impedance.stiffness': 12.5}


def _law(values, beam=PAPER_BEAM):
    return SlidingModeLaw(design_surface(beam, ControllerSettings.from_values(values)))


def _run(law, plant, steps, x_d, record_every=0):
    norms = []
    for k in range(steps):
        m = plant.measure()
        u = law.compute(m['x'], m['x_dot'], m['q'], m['q_dot'], m['force'], x_d, 0.0, 0.0)
        plant.step(u)
        if record_every and k % record_every == 0:
            norms.append(float(np.linalg.norm(plant.p)))
    return norms


def test_contact_steady_state_on_the_design_model():
    law = _law(CONTACT)
    design = law.design
    x_wall, depth, k_e = 0.16, 0.02, 100.0
    plant = MeasuredPlant(design.model, law.period, k_e, x_wall)
    plant.set_tip(x_wall)
    K = design.settings.impedance_stiffness
    _run(law, plant, 60000, x_wall + depth)  # 60 s; slowest contact pole -0.22 1/s
    m = plant.measure()
    penetration = m['x'] - x_wall
    assert penetration == pytest.approx(K * depth / (K + k_e), rel=1e-4)
    assert m['force'] == pytest.approx(K * k_e * depth / (K + k_e), rel=1e-4)
    assert abs(law.state()['s']) < 1e-7


@pytest.mark.parametrize('period, stable', [(0.001, True), (0.002, False)])
def test_sampled_analysis_agrees_with_simulation(period, stable):
    values = dict(CONTACT, **{'control.period': period})
    law = _law(values)
    plant_model = ModalModel(PAPER_BEAM, 4)
    analysis = analyze_design(law.design, plant_model, (100.0,))
    result = analysis.closed_loop[1]
    assert result.stable is stable
    # At rest pressed 1 cm into the wall, pushed off it: the deviation of the real plant and
    # law (in contact, sat in its linear region) evolves by the analysed transition matrix.
    growth, regime_kept, linear = deviation_growth(law.design, plant_model, 100.0, 400,
                                                   every=50, deviation=1e-13)
    assert regime_kept and linear
    if stable:
        assert max(growth) < 10.0
    else:
        assert growth[-1] > 1e6  # diverges
        # growth per step matches the predicted spectral radius
        rate = (growth[8] / growth[2]) ** (1.0 / 300.0)
        assert rate == pytest.approx(result.sampled_spectral_radius, rel=1e-4)


def test_unstable_free_design_diverges_and_stable_does_not():
    plant_model = ModalModel(PAPER_BEAM, 4)
    for period in (0.001, 0.002):
        law = _law({'control.period': period})
        stable = analyze_design(law.design, plant_model, ()).free.stable
        assert stable is (period == 0.001)
        # Small perturbation (linear region of sat): exponential growth or decay.
        plant = MeasuredPlant(plant_model, period)
        plant.set_tip(1e-18)
        norms = _run(law, plant, 500, 0.0, record_every=50)
        assert (norms[-1] > 1e6 * norms[0]) is (not stable)
        # Step of x_d by 1 mm: converges, or sat caps the growth into a sustained
        # oscillation of s well outside the boundary layer (never settles).
        law.reset()
        plant = MeasuredPlant(plant_model, period)
        plant.set_tip(0.08)
        tail = []
        for k in range(4000):
            m = plant.measure()
            plant.step(law.compute(m['x'], m['x_dot'], m['q'], m['q_dot'], 0.0, 0.081, 0.0,
                                   0.0))
            tail.append(abs(law.state()['s']))
        settled = max(tail[-100:]) < 1e-5
        assert settled is stable
        if not stable:
            phi = law.design.settings.reaching_boundary_layer
            assert min(max(tail[-100:]), max(tail[-200:-100])) > 10.0 * phi


def test_bumpless_redesign_keeps_the_command():
    law = _law({})
    plant = MeasuredPlant(ModalModel(PAPER_BEAM, 4), law.period)
    plant.set_tip(0.08)
    for k in range(200):
        m = plant.measure()
        u = law.compute(m['x'], m['x_dot'], m['q'], m['q_dot'], 0.3, 0.09, 0.05, 0.1)
        plant.step(u)
    # "Same measurements": the next step is computed from the measurements of the last one.
    reference = copy.deepcopy(law)
    u_old = reference.compute(m['x'], m['x_dot'], m['q'], m['q_dot'], 0.3, 0.09, 0.05, 0.1)
    s_old = reference.state()['s']
    for values in (CONTACT, {'design.modes': 1, 'impedance.stiffness': 8.0},
                   dict(CONTACT, **{'reaching.alpha': 500.0, 'reaching.boundary_layer': 0.1})):
        retuned = copy.deepcopy(law)
        info = retuned.redesign(design_surface(PAPER_BEAM, ControllerSettings.from_values(values)))
        assert info['bumpless']
        u_new = retuned.compute(m['x'], m['x_dot'], m['q'], m['q_dot'], 0.3, 0.09, 0.05, 0.1)
        assert u_new == pytest.approx(u_old, rel=1e-9, abs=1e-9)
        assert retuned.state()['s'] == pytest.approx(s_old, rel=1e-9, abs=1e-12)
    # Without the re-set the command would jump: the test can fail.
    jumped = copy.deepcopy(law)
    jumped._set_design(design_surface(PAPER_BEAM, ControllerSettings.from_values(CONTACT)))
    u_jump = jumped.compute(m['x'], m['x_dot'], m['q'], m['q_dot'], 0.3, 0.09, 0.05, 0.1)
    assert abs(u_jump - u_old) > 1e-3


def test_impedance_error_is_m_times_the_reaching_law_in_the_rigid_limit():
    law = _law({'design.modes': 0, 'reaching.boundary_layer': 1.0})
    st = law.design.settings
    u = law.compute(0.1, 0.2, [], [], 0.5, 0.08, 0.05, 0.3)
    state = law.state()
    s = state['s']
    expected = -st.impedance_mass * (st.reaching_k * s / st.reaching_boundary_layer
                                     + st.reaching_alpha * s)
    assert state['impedance_error'] == pytest.approx(expected, rel=1e-12)
    assert state['u'] == u and state['e'] == pytest.approx(0.02)
    assert state['x_d'] == 0.08 and state['eta'] == 0.0
    law.compute(0.1, 0.2, [], [], 0.5, 0.08, 0.05, 0.3)
    assert law.state()['eta'] == pytest.approx(
        st.control_period * (st.impedance_stiffness * 0.02 + 0.5))


def test_law_uses_only_the_first_design_modes():
    law = _law({})
    u2 = law.compute(0.1, 0.0, [1e-3, 2e-4], [0.0, 0.0], 0.0, 0.1, 0.0, 0.0)
    law.reset()
    u4 = law.compute(0.1, 0.0, [1e-3, 2e-4, 5.0, 7.0], [0.0, 0.0, 3.0, 1.0], 0.0, 0.1, 0.0,
                     0.0)
    assert u2 == u4


@pytest.mark.parametrize('kwargs, error, text', [
    ({'x': float('nan')}, ValueError, 'x must be finite'),
    ({'force': 'a'}, TypeError, 'force must be a real number'),
    ({'x_d': True}, TypeError, 'x_d must be a real number'),
    ({'q': [0.0]}, ValueError, 'at least design.modes = 2 entries, found 1'),
    ({'q_dot': [[0.0, 0.0]]}, ValueError, 'found shape (1, 2)'),
    ({'q_dot': [0.0, 0.0, 0.0]}, ValueError, 'same shape'),
])
def test_law_validates_inputs(kwargs, error, text):
    law = _law({})
    args = dict(x=0.0, x_dot=0.0, q=[0.0, 0.0], q_dot=[0.0, 0.0], force=0.0, x_d=0.0,
                x_d_dot=0.0, x_d_ddot=0.0)
    args.update(kwargs)
    with pytest.raises(error) as info:
        law.compute(**args)
    assert text in str(info.value)

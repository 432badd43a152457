"""``control.delay_steps = 1``: the predictor, the delayed sampled loop, the protocol rules.

The analysis of the delayed loop is checked against the real plant and the real law stepped
in time with the command applied one period late; the predictor against an independent
integrator of the design model; the gate and the responder against the protocol's rules. The
graph against the batch engine with a delay is in ``test_run_equals_batch.py``.
"""

from pathlib import Path

import numpy as np
import pytest
from support.closed_loop_sim import equilibrium, wall_plant
from scipy.integrate import solve_ivp

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.design.closed_loop import HeldLoop
from flexlink_impedance_controller.design.surface import design_surface
from flexlink_impedance_controller.design.predictor import one_step_predictor
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_msgs_py.lockstep import CommandFault, CommandGate, GateMode, Reply, Responder
from flexlink_msgs_py.params import ParameterError
from flexlink_plant.model import modal_model, PAPER_BEAM

REPO = Path(__file__).resolve().parents[4]
PLANT = modal_model(PAPER_BEAM, 4)
MS = 1_000_000


def _design(delay, period=0.001):
    return design_surface(PAPER_BEAM, ControllerSettings.defaults(
        control_delay_steps=delay, control_period=period))


def test_predictor_is_the_design_model_integrated_over_a_period():
    design = _design(1)
    predictor = one_step_predictor(design)
    A, B, B_f, B_d = design.A[1:, 1:], design.B[1:], design.B_f[1:], design.B_d[1:]
    m0 = np.array([0.01, -0.2, 1e-3, 0.05, -2e-4, 0.3])
    u, f, x_d_ddot = 12.0, 0.4, -0.7
    exact = solve_ivp(lambda t, m: A @ m + B * u + B_f * f + B_d * x_d_ddot, (0.0, 0.001),
                      m0, method='DOP853', rtol=1e-12, atol=1e-15).y[:, -1]
    predicted = predictor.predict(m0, u, f, x_d_ddot)
    np.testing.assert_allclose(predicted, exact, rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize('k_e', [0.0, 1000.0])
def test_delayed_loop_analysis_is_the_real_plant_and_law_stepped_in_time(k_e):
    # A deviation of the hub rate evolves, in the real plant with the law's command applied
    # one period late (the law predicting), exactly as the analysed transition matrix says.
    design = _design(1)
    period = design.settings.control_period
    loop = HeldLoop(PLANT, design.n_design, k_e, period)
    Phi = loop.transition_matrix(design)
    assert Phi.shape == (2 * PLANT.n_modes + 5,) * 2
    order = PLANT.interleaved_order()
    steps, deviation = 200, 1e-7
    ends = []
    for start in (0.0, deviation):
        law, tip, q, x_d = equilibrium(design, PLANT, k_e)
        plant = wall_plant(PLANT, period, k_e)
        plant.reset(tip, theta_dot=start, q=q)
        held = 0.0
        for _ in range(steps):
            x, x_dot, force, q_k, q_dot_k = plant.measurements()
            u = law.compute(x, x_dot, q_k, q_dot_k, force, x_d, 0.0, 0.0)
            plant.step(held)
            held = u
        assert not plant.contact_events and abs(law.state()['s']) < 0.01  # linear, one regime
        ends.append(plant.state[order])
    w0 = np.zeros(Phi.shape[0])
    w0[1] = deviation  # theta' in the interleaved order
    predicted = (np.linalg.matrix_power(Phi, steps) @ w0)[:len(order)]
    np.testing.assert_allclose(ends[1] - ends[0], predicted, rtol=0,
                               atol=1e-5 * np.linalg.norm(predicted))


def test_the_predictor_is_what_keeps_the_delayed_loop_stable():
    # At 1 ms the paper's gains with the command one period late: without the prediction the
    # loop grows (the delay was never designed for), with it the analysed radius is < 1.
    growth = {}
    for predict in (False, True):
        design = _design(1 if predict else 0)
        law, tip, q, x_d = equilibrium(design, PLANT, 0.0)
        plant = wall_plant(PLANT, 0.001, 0.0)
        plant.reset(tip, theta_dot=1e-9, q=q)
        held = 0.0
        for _ in range(200):
            x, x_dot, force, q_k, q_dot_k = plant.measurements()
            u = law.compute(x, x_dot, q_k, q_dot_k, force, x_d, 0.0, 0.0)
            plant.step(held)
            held = u
        growth[predict] = np.linalg.norm(plant.state) / 1e-9
    assert growth[False] > 100.0 and growth[True] < 10.0
    assert HeldLoop(PLANT, 2, 0.0, 0.001).spectral_radius(_design(1)) < 1.0


def test_gate_takes_a_command_one_period_ahead_and_no_further():
    gate = CommandGate(100.0, GateMode.LOCKSTEP, 0.0, lead_ns=MS)
    gate.open(0)
    assert gate.offer(MS, 1.5).value == 1.5  # early, for the next instant
    assert gate.offer(MS, 1.5).fault is CommandFault.DUPLICATE
    assert gate.offer(0, 2.0).fault is CommandFault.STALE  # older than one taken
    assert gate.offer(3 * MS, 1.0).fault is CommandFault.FUTURE
    gate.open(MS)
    assert gate.offer(MS, 1.5).fault is CommandFault.DUPLICATE
    assert gate.offer(2 * MS, 999.0).fault is CommandFault.LIMIT
    assert gate.held == 1.5
    realtime = CommandGate(100.0, GateMode.REALTIME, 0.0, lead_ns=MS)
    realtime.open(0)
    assert realtime.offer(MS, 1.0).value == 1.0
    assert realtime.offer(3 * MS, 1.0).fault is CommandFault.FUTURE
    with pytest.raises(ValueError, match='lead_ns must be an integer >= 0'):
        CommandGate(100.0, lead_ns=-1)
    # A plant without the delay names the mismatch when a delayed controller answers.
    undelayed = CommandGate(100.0, GateMode.LOCKSTEP, 0.0)
    undelayed.open(0)
    refusal = undelayed.offer(MS, 1.0)
    assert refusal.fault is CommandFault.FUTURE
    assert 'control.delay_steps = 1: give both nodes the same value' in refusal.message


def test_responder_with_depth_two_resends_the_answer_before_the_newest():
    responder = Responder(depth=2)
    for t_ns in (0, MS, 2 * MS):
        assert responder.classify(t_ns) is Reply.NEW
        responder.record(t_ns, ('command', t_ns + MS))
    assert responder.classify(MS) is Reply.RESEND
    assert responder.resend(MS) == ('command', 2 * MS)
    assert responder.classify(0) is Reply.STALE and responder.resend(0) is None
    assert responder.answer == ('command', 3 * MS)
    with pytest.raises(ValueError, match='depth must be an integer >= 1'):
        Responder(depth=0)


CASE_A = REPO / 'scenarios' / 'case_a.yaml'


def test_batch_with_a_delay_applies_each_command_one_period_late():
    scenario = load_scenario(CASE_A)
    delayed = run_batch(scenario, ['control.delay_steps=1'], duration=0.05).run
    assert np.isnan(delayed.u[0]) and np.all(np.isfinite(delayed.u[1:]))
    # The first step runs on the held 0 (the hub torque of a zero command from rest is 0);
    # the command stored at step k is the one applied over the step into k + 1.
    assert delayed.tau[0] == 0.0 and delayed.theta_dot[1] == 0.0
    theta_ddot = np.diff(delayed.theta_dot) / 0.001
    np.testing.assert_allclose(theta_ddot[1:], delayed.u[1:-1], rtol=1e-9, atol=1e-9)
    undelayed = run_batch(scenario, duration=0.05).run
    assert not np.array_equal(delayed.x, undelayed.x)


def test_refused_switch_with_a_delay_ends_one_control_instant_later():
    # Case (c), K = 8, strict: the switch at contact is refused. Without a delay the state of
    # the next control instant is the last (unanswered); with one, the command computed at
    # the last answered instant still applies, so one more state, as in the graph.
    scenario = load_scenario(REPO / 'scenarios' / 'case_c_k8.yaml')
    runs = {delay: run_batch(scenario, ['validation.strict=true',
                                        f'control.delay_steps={delay}'], duration=2.5)
            for delay in (0, 1)}
    for result in runs.values():
        assert result.exit_code == 1 and 'refused' in result.reason
        refused = next(e for e in result.run.events if e['what'] == 'contact_gains')
        assert not refused['accepted']
    switch_s = {delay: next(e['time_s'] for e in r.run.events) for delay, r in runs.items()}
    assert runs[0].run.t[-1] == pytest.approx(switch_s[0] + 0.001)
    assert runs[1].run.t[-1] == pytest.approx(switch_s[1] + 0.002)
    assert np.isnan(runs[1].run.u[-1]) and np.isfinite(runs[1].run.u[-2])


def test_delay_steps_outside_zero_and_one_is_refused():
    with pytest.raises(ParameterError, match=r'control.delay_steps = 2 refused'):
        run_batch(load_scenario(CASE_A), ['control.delay_steps=2'], duration=0.01)

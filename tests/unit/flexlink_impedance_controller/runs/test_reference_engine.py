"""Tests of the ROS-free batch engine (``run_batch``).

The engine's loop is written for speed; :func:`reference_run` below is the plain loop over the
public APIs of :class:`FlexiblePlant`, :class:`ControllerCore` and :class:`ScenarioSchedule`
(the order the node graph uses). The two must give the same trajectory to round-off.
"""

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import load_scenario, scenario_from_dict
from flexlink_impedance_controller.scenario.schedule import ScenarioSchedule
from flexlink_msgs_py.params import ParameterError
from flexlink_plant.plant import plant_from_values

SCENARIO_DIR = Path(__file__).resolve().parents[4] / 'scenarios'
SERIES = ('t', 'theta', 'theta_dot', 'q', 'q_dot', 'x', 'x_dot', 'force', 'tau', 'u', 'x_d',
          's', 'eta', 'impedance_error')


def case_a(**changes):
    """The case (a) scenario, with top-level keys of the YAML document replaced."""
    document = yaml.safe_load((SCENARIO_DIR / 'case_a.yaml').read_text())
    document.update(changes)
    return scenario_from_dict(document, source='case_a (test)')


def reference_run(scenario, sets=()):
    """The straightforward loop: sample, schedule, desired, controller, gate, step.

    Measurements go to the controller as lists and the command to the plant as a NumPy
    scalar, so the law's full input validation and the plant's general type check run here
    (the batch engine takes the fast paths). The command rules are written out here (not the
    engine's CommandGate): a command is computed at whole multiples of control.period only,
    a non-finite one or one above command.max_abs is replaced by the last valid one, and the
    plant holds the applied command between control instants.
    """
    parameters = resolve_run(scenario, sets)
    scenario = parameters.scenario
    plant = plant_from_values(parameters.plant)
    controller = ControllerCore(parameters.controller)
    schedule = ScenarioSchedule(scenario, plant.step_ns)
    period_ns = round(parameters.controller['control.period'] * 1e9)
    limit = parameters.plant['command.max_abs']
    applied = 0.0
    rows, events = [], []
    nan = math.nan
    for k in range(10 ** 7):
        sample = plant.sample()
        t_s = sample.t_ns * 1e-9
        # Pipelined scenario: x_d of the phase decided from the states up to k - 1.
        x_d, x_d_dot, x_d_ddot = schedule.desired(t_s)
        row = {'t': t_s, 'theta': sample.theta, 'theta_dot': sample.theta_dot,
               'q': sample.q, 'q_dot': sample.q_dot, 'x': sample.x, 'x_dot': sample.x_dot,
               'force': sample.force, 'tau': sample.tau, 'x_d': nan, 'u': nan, 's': nan,
               'eta': nan, 'impedance_error': nan}
        rows.append(row)
        if schedule.finished(k):
            break
        if sample.t_ns % period_ns == 0:
            u = controller.compute(sample.x, sample.x_dot, list(sample.q), list(sample.q_dot),
                                   sample.force, x_d, x_d_dot, x_d_ddot)
            state = controller.controller_state()
            row.update(u=u, x_d=x_d, s=state['s'], eta=state['eta'],
                       impedance_error=state['impedance_error'])
            if math.isfinite(u) and abs(u) <= limit:
                applied = u
        for action in schedule.update(k, sample.force):  # applies from step k + 1
            accepted = True
            if action.what == 'contact_gains':
                accepted, _ = controller.try_set(action.parameters)
            events.append((action.what, action.time_s, accepted))
        plant.step(np.float64(applied))
    series = {name: np.array([row[name] for row in rows]) for name in SERIES}
    return series, events, plant.contact_events


@pytest.fixture(scope='module')
def case_a_5s():
    return run_batch(load_scenario(SCENARIO_DIR / 'case_a.yaml'))


@pytest.fixture(scope='module')
def case_a_settled():
    # Case (a) is within 5 % of eqs. 69-71 from about t = 18 s and within 1 % from about
    # t = 25 s (measured); 30 s leaves the last seconds settled.
    return run_batch(load_scenario(SCENARIO_DIR / 'case_a.yaml'), duration=30.0)


def test_batch_trajectory_equals_the_reference_loop(case_a_5s):
    reference, events, _ = reference_run(load_scenario(SCENARIO_DIR / 'case_a.yaml'))
    run = case_a_5s.run
    for name in SERIES:
        np.testing.assert_allclose(getattr(run, name), reference[name], rtol=1e-12,
                                   atol=1e-12, err_msg=name)
    assert [(e['what'], e['time_s'], e['accepted']) for e in run.events] == events


def test_batch_equals_reference_through_contact_and_release():
    # A stiffer wall and a shallow target: contact begins and ends inside steps, so the
    # plant's event location (its slow path) runs many times during the run.
    document = yaml.safe_load((SCENARIO_DIR / 'case_a.yaml').read_text())
    document['duration'] = 2.5
    document['plant']['wall.stiffness'] = 1000.0
    document['contact']['desired'] = {'kind': 'constant', 'offset_from_wall': 0.001}
    scenario = scenario_from_dict(document, source='bouncing (test)')
    reference, events, contact_events = reference_run(scenario)
    assert len(contact_events) >= 1
    result = run_batch(scenario)
    assert result.exit_code == 0
    for name in SERIES:
        np.testing.assert_allclose(getattr(result.run, name), reference[name], rtol=1e-12,
                                   atol=1e-12, err_msg=name)


def test_batch_is_deterministic(case_a_5s):
    again = run_batch(load_scenario(SCENARIO_DIR / 'case_a.yaml'))
    for name in SERIES:
        np.testing.assert_array_equal(getattr(again.run, name), getattr(case_a_5s.run, name))


def test_case_a_detects_contact_and_switches_gains(case_a_5s):
    assert case_a_5s.exit_code == 0, case_a_5s.reason
    run = case_a_5s.run
    assert run.t[-1] == pytest.approx(5.0)
    assert run.t.size == 5001
    first_force = run.t[np.argmax(run.force > 0.0)]
    assert 1.5 < first_force < 1.9
    whats = [event['what'] for event in run.events]
    assert whats == ['contact_gains', 'contact_desired']
    for event in run.events:
        assert event['accepted'], event
        assert 1.5 < event['time_s'] < 1.9
    switch = run.events[0]['time_s']
    # The switch follows the first contact by the debounce (3 steps above 0.05 N).
    assert first_force < switch < first_force + 0.05
    after = run.t > switch + 1e-9
    assert np.all(run.x_d[after][:-1] == pytest.approx(0.18))
    assert np.isnan(run.x_d[-1])  # the last state is not answered, as in the graph
    assert np.all(np.isnan(run.u[-1:])) and np.all(np.isfinite(run.u[:-1]))


def test_case_a_steady_state_matches_eqs_69_to_71(case_a_settled):
    assert case_a_settled.exit_code == 0, case_a_settled.reason
    run = case_a_settled.run
    stiffness, wall_stiffness, depth = 12.5, 100.0, 0.02
    penetration = stiffness * depth / (stiffness + wall_stiffness)
    force = stiffness * wall_stiffness * depth / (stiffness + wall_stiffness)
    last = run.t > run.t[-1] - 2.0
    assert np.mean(run.x[last] - 0.16) == pytest.approx(penetration, rel=0.05)
    assert np.mean(run.force[last]) == pytest.approx(force, rel=0.05)
    # Settled: over the last two seconds the force moves by less than 2 % (a slow creep,
    # the vibration has died out).
    assert np.ptp(run.force[last]) < 0.02 * force


def test_refused_switch_ends_the_run_with_exit_code_1():
    document = yaml.safe_load((SCENARIO_DIR / 'case_a.yaml').read_text())
    contact = copy.deepcopy(document['contact'])
    contact['gains']['impedance.mass'] = 0.001  # sampled loop unstable at T_c = 1 ms
    scenario = case_a(contact=contact, duration=3.0)
    result = run_batch(scenario)
    assert result.exit_code == 1
    assert 'refused' in result.reason and 'unstable' in result.reason
    assert result.run.events[0]['what'] == 'contact_gains'
    assert not result.run.events[0]['accepted']
    # The switch step's command was computed before the scenario saw that step (pipelined);
    # as in the graph, the plant takes that step and the state of the next control instant
    # (here the next step) is the last one, unanswered.
    assert result.run.t[-1] == pytest.approx(result.run.events[0]['time_s'] + 1e-3)
    assert np.isfinite(result.run.u[-2]) and np.isnan(result.run.u[-1])


def test_duration_is_validated():
    with pytest.raises(ValueError, match='duration'):
        run_batch(load_scenario(SCENARIO_DIR / 'case_a.yaml'), duration=-1.0)


def _assert_equal_to_reference(result, reference):
    for name in SERIES:
        np.testing.assert_allclose(getattr(result.run, name), reference[name], rtol=1e-12,
                                   atol=1e-12, err_msg=name)


def test_command_limit_is_applied_by_the_batch_engine():
    # |u| > command.max_abs = 5 is refused from the first step: the plant holds u = 0 and
    # the arm never moves (the node graph's plant does the same; it used to be ignored here).
    scenario = case_a(duration=0.3)
    result = run_batch(scenario, ['command.max_abs=5'])
    reference, _, _ = reference_run(scenario, ['command.max_abs=5'])
    _assert_equal_to_reference(result, reference)
    assert result.faults == {'command_limit': 300}
    assert np.all(result.run.theta == result.run.theta[0]) and np.all(result.run.q == 0.0)
    assert np.nanmax(np.abs(result.run.u)) > 5.0


def test_finer_plant_step_holds_the_command_between_control_instants():
    scenario = case_a(duration=0.05)
    sets = ['plant.step=0.0001']
    result = run_batch(scenario, sets)
    reference, _, _ = reference_run(scenario, sets)
    _assert_equal_to_reference(result, reference)
    run = result.run
    assert run.t.size == 501
    control = np.isfinite(run.u[:-1])
    assert control.sum() == 50 and np.all(control[::10])
    # Exact integration: holding u over ten 0.1 ms steps equals one 1 ms step.
    coarse = run_batch(scenario).run
    np.testing.assert_allclose(run.theta[::10], coarse.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.q[::10], coarse.q, rtol=0, atol=1e-12)


def test_control_period_must_be_a_multiple_of_the_plant_step():
    with pytest.raises(ParameterError, match=r'control.period = 0.001 s refused: must be a '
                       r'whole multiple of plant.step = 0.002 s'):
        run_batch(case_a(duration=0.1), ['plant.step=0.002'])

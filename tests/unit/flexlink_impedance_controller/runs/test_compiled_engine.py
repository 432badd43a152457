"""Tests of the compiled engine (``fast.run_fast``) against the reference engines.

Two references: :func:`batch.run_batch` (bit for bit wherever its semantics and the fast
engine's agree) and :func:`gated_reference` below, the plain loop over the reference objects
with the command gate and the control sampling of the issue (what ``run_batch`` is getting),
bit for bit everywhere.
"""

from dataclasses import replace
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.runs.compiled_engine import build_run, run_fast
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import load_scenario, scenario_from_dict
from flexlink_impedance_controller.scenario.schedule import ScenarioSchedule
from flexlink_plant.plant import PlantDiverged, plant_from_values

SCENARIO_DIR = Path(__file__).resolve().parents[4] / 'scenarios'
SERIES = ('t', 'theta', 'theta_dot', 'q', 'q_dot', 'x', 'x_dot', 'force', 'tau', 'u', 'x_d',
          's', 'eta', 'impedance_error')


def gated_reference(scenario, sets=(), duration=None):
    """run_batch's loop with the command gate and control sampling, one call per step.

    Returns
    -------
    dict
        Series name -> array, plus ``events``, ``exit_code``, ``refused`` and
        ``contact_events`` (the plant's located contact changes).
    """
    parameters = resolve_run(scenario, sets, duration=duration)
    scenario = parameters.scenario
    plant_values, controller_values = parameters.plant, parameters.controller
    plant = plant_from_values(plant_values)
    controller = ControllerCore(controller_values)
    schedule = ScenarioSchedule(scenario, plant.step_ns)
    limit = plant_values['command.max_abs']
    n = plant.model.n_modes
    valid, refused, events, exit_code = 0.0, 0, [], 0
    rows = []
    nan = math.nan
    for k in range(10 ** 7):
        x, x_dot, force, q, q_dot = plant.measurements()
        z = plant.state
        t_s = plant.time_ns * 1e-9
        row = {'t': t_s, 'theta': z[0], 'theta_dot': z[n + 1], 'q': q, 'q_dot': q_dot, 'x': x,
               'x_dot': x_dot, 'force': force, 'held': valid, 'u': nan, 'x_d': nan, 's': nan,
               'eta': nan, 'impedance_error': nan}
        rows.append(row)
        if schedule.finished(k):
            break
        # Pipelined scenario: x_d of the phase decided up to k - 1, switches after step k.
        x_d, x_d_dot, x_d_ddot = schedule.desired(t_s)
        period_ns = int(round(controller.values['control.period'] * 1e9))
        if plant.time_ns % period_ns == 0:
            row['x_d'] = x_d
            u = controller.compute(x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot)
            row['u'] = u
            row['s'], row['impedance_error'], row['eta'] = controller.law.last_step()[:3]
            if math.isfinite(u) and abs(u) <= limit:
                valid = u
            else:
                refused += 1
        stop = False
        for action in schedule.update(k, force):
            accepted = True
            if action.what == 'contact_gains':
                accepted, _ = controller.try_set(action.parameters)
                stop = stop or not accepted
            events.append((action.what, action.time_s, accepted))
        if stop:
            exit_code = 1
            break
        try:
            plant.step(valid)
        except PlantDiverged:
            exit_code = 1
            break
    out = {name: np.array([row[name] for row in rows]) for name in rows[0]}
    # 'held' of row k is the command applied over step k - 1 (0.0 into the first state).
    held = out.pop('held')
    states = np.column_stack([out['theta'], out['q'], out['theta_dot'], out['q_dot']])
    out['tau'] = plant.hub_torques(states, held, out['force'])
    out.update(events=events, exit_code=exit_code, refused=refused,
               contact_events=list(plant.contact_events))
    return out


def assert_same(run, reference, names=SERIES, stop=None):
    """Every series of ``run`` equals ``reference`` bit for bit (NaN where NaN)."""
    for name in names:
        mine = getattr(run, name)[:stop]
        theirs = (reference[name] if isinstance(reference, dict)
                  else getattr(reference, name))[:stop]
        assert mine.shape == theirs.shape, f'{name}: shape {mine.shape} != {theirs.shape}'
        if not np.array_equal(mine, theirs, equal_nan=True):
            bad = np.nonzero(~((mine == theirs) | (np.isnan(mine) & np.isnan(theirs))))[0]
            raise AssertionError(f'{name} differs first at index {bad[0]}: {mine[bad[0]]!r} '
                                 f'!= {theirs[bad[0]]!r}')


@pytest.fixture(scope='module')
def case_a():
    return load_scenario(SCENARIO_DIR / 'case_a.yaml')


def test_case_a_bit_identical_to_run_batch(case_a):
    reference = run_batch(case_a, duration=4.0)
    fast = run_fast(case_a, duration=4.0)
    assert fast.exit_code == reference.exit_code == 0
    assert fast.reason == reference.reason
    assert_same(fast.run, reference.run)
    assert fast.run.events == reference.run.events
    assert fast.run.metadata['engine'] == 'fast'
    assert fast.run.metadata['refused_commands'] == 0


def test_case_a_many_contact_events(case_a):
    """Separations and re-contacts (each located by the plant's own search) and a damped wall."""
    sets = ['wall.damping=0.3', 'initial.tip_position=0.1']
    reference = run_batch(case_a, sets, 3.0)
    fast = run_fast(case_a, sets, 3.0)
    gated = gated_reference(case_a, sets, 3.0)
    assert len(gated['contact_events']) >= 3  # the run does exercise the event path
    assert_same(fast.run, reference.run)
    assert_same(fast.run, gated)
    assert fast.run.events == reference.run.events


def test_case_c_k8_divergence_with_gate_hits():
    """Case (c), K = 8: the contact loop grows until commands exceed command.max_abs."""
    scenario = load_scenario(SCENARIO_DIR / 'case_c_k8.yaml')
    fast = run_fast(scenario, duration=40.0)
    gated = gated_reference(scenario, duration=40.0)
    refused = fast.run.metadata['refused_commands']
    assert refused == gated['refused'] > 0
    assert fast.exit_code == gated['exit_code'] == 1
    assert 'plant stopped' in fast.reason
    assert_same(fast.run, gated)
    # Until the first refused command the gate changes nothing: equal to run_batch too.
    first = int(np.argmax(np.abs(np.nan_to_num(fast.run.u)) > 1e4))
    assert first > 0
    reference = run_batch(scenario, duration=40.0)
    assert_same(fast.run, reference.run, stop=first + 1)
    # The run ended early: its arrays hold its own steps, not the buffers of the 40 s asked.
    size = fast.run.t.size
    assert size < 40_000
    n_states = 2 * fast.run.n_modes + 2
    for name in ('t', 'theta', 'q', 'q_dot', 'x', 'force', 'u', 'x_d'):
        root = getattr(fast.run, name)
        while root.base is not None:
            root = root.base
        assert root.nbytes <= 8 * n_states * size, name  # at most the states of its steps


def test_small_command_limit_gate(case_a):
    """Many refusals from a tight limit: the last valid command is held each time."""
    sets = ['command.max_abs=40.0']
    fast = run_fast(case_a, sets, 1.5)
    gated = gated_reference(case_a, sets, 1.5)
    assert fast.run.metadata['refused_commands'] == gated['refused'] > 10
    assert_same(fast.run, gated)


def test_control_sampling_every_second_step(case_a):
    """plant.step 0.5 ms, control.period 1 ms: commands at even steps, held in between."""
    sets = ['plant.step=0.0005']
    fast = run_fast(case_a, sets, 2.5)
    gated = gated_reference(case_a, sets, 2.5)
    assert_same(fast.run, gated)
    computed = np.isfinite(fast.run.u[:-1])
    assert computed[::2].all() and not computed[1::2].any()
    assert fast.run.events == [] or fast.run.events[0]['accepted']


def test_free_motion_without_contact_section():
    document = yaml.safe_load((SCENARIO_DIR / 'case_a.yaml').read_text())
    del document['contact']
    document['plant']['wall.enabled'] = False
    scenario = scenario_from_dict(document, source='free (test)')
    reference = run_batch(scenario, duration=1.0)
    fast = run_fast(scenario, duration=1.0)
    assert_same(fast.run, reference.run)


def test_duration_not_a_whole_number_of_steps(case_a):
    reference = run_batch(case_a, duration=0.0105)
    fast = run_fast(case_a, duration=0.0105)
    assert_same(fast.run, reference.run)


def test_build_run_checks_its_input(case_a):
    with pytest.raises(TypeError, match='scenario must be a Scenario'):
        build_run('case_a.yaml')
    setup = build_run(case_a, ['impedance.stiffness=12.0'], 1.0)
    assert setup.controller.values['impedance.stiffness'] == 12.0
    assert setup.plant.step_ns == 1_000_000


def test_control_period_not_a_multiple_of_the_step(case_a):
    with pytest.raises(ValueError, match='whole multiple of plant.step'):
        run_fast(case_a, ['plant.step=0.0007'], 0.1)


def test_sweep_set_up_gives_the_same_run(case_a):
    """reuse_designs (sweeps): cached validations and no YAML text, the same numbers."""
    sets = ['wall.stiffness=300.0', 'impedance.stiffness=14.0']
    plain = run_fast(case_a, sets, 2.0)
    for _ in range(2):  # the second time from the cache
        reused = run_fast(case_a, sets, 2.0, reuse_designs=True)
        assert_same(reused.run, plain.run)
        assert reused.run.events == plain.run.events
    with_text = resolve_run(case_a, sets, duration=2.0).scenario
    without = resolve_run(case_a, sets, duration=2.0, with_text=False).scenario
    assert without.raw_text == '' and with_text.raw_text
    assert replace(without, raw_text='') == replace(with_text, raw_text='')
    refused = ['impedance.stiffness=4.0']
    for reuse in (False, True, True):
        with pytest.raises(DesignError, match='free-phase gains refused'):
            run_fast(case_a, refused, 1.0, reuse_designs=reuse)


def test_refused_switch_ends_both_engines_alike():
    # A switch refused at step k: the command of step k was computed before (pipelined), the
    # plant takes that step and the next control instant's state is the last one.
    scenario = load_scenario(SCENARIO_DIR / 'case_c_k8.yaml')
    sets = ['validation.strict=true']
    fast = run_fast(scenario, sets, duration=2.0)
    batch = run_batch(scenario, sets, duration=2.0)
    assert fast.exit_code == batch.exit_code == 1
    assert fast.reason == batch.reason and 'refused' in fast.reason
    assert_same(fast.run, batch.run)
    assert np.isnan(fast.run.u[-1]) and np.isfinite(fast.run.u[-2])


def same_as_run_batch(file, sets, duration):
    """``run_fast`` of a scenario file equals ``run_batch``: outcome, series, events, refusals."""
    scenario = load_scenario(SCENARIO_DIR / file)
    reference = run_batch(scenario, sets, duration)
    fast = run_fast(scenario, sets, duration)
    assert (fast.exit_code, fast.reason) == (reference.exit_code, reference.reason)
    assert_same(fast.run, reference.run)
    assert fast.run.events == reference.run.events
    assert fast.run.metadata['refused_commands'] == sum(reference.faults.values())
    return fast


DELAYED = {
    # contact, the accepted switch and its bumpless redesign on the predicted state
    'case_a': ('case_a.yaml', [], 3.0),
    'contact events': ('case_a.yaml', ['wall.damping=0.3', 'initial.tip_position=0.1'], 3.0),
    'gate hits': ('case_a.yaml', ['command.max_abs=40.0'], 1.5),
    # a switch refused at a step between control instants: the run ends one instant later
    'refused switch': ('case_c_k8.yaml', ['validation.strict=true', 'plant.step=0.0005',
                                          'wall.position=0.1'], 1.0),
    # the contact loop grows into gate refusals until the plant stops
    'divergence': ('case_c_k8.yaml', [], 30.0),
}


@pytest.mark.parametrize('name', list(DELAYED))
def test_command_delay_bit_identical_to_run_batch(name):
    """control.delay_steps = 1: the prediction, the queued command and the shifted outputs."""
    file, sets, duration = DELAYED[name]
    fast = same_as_run_batch(file, ['control.delay_steps=1', *sets], duration)
    assert np.isnan(fast.run.u[0])  # no command applies at the first instant but the held one
    if name in ('gate hits', 'divergence'):
        assert fast.run.metadata['refused_commands'] > 0
    if name == 'refused switch':
        assert fast.exit_code == 1 and 'refused' in fast.reason


BASELINES = {
    # contact, the accepted switch at contact and the law's own retune
    'case_a': ('case_a.yaml', [], 4.0),
    'contact events': ('case_a.yaml', ['wall.damping=0.3', 'initial.tip_position=0.1'], 3.0),
    'gate hits': ('case_a.yaml', ['command.max_abs=3.0'], 2.0),
    'every second step': ('case_a.yaml', ['plant.step=0.0005'], 2.5),
    # the collocated law's contact instability against a stiff wall: gate refusals until the
    # plant stops (docs/baseline-collocated.md)
    'stiff wall': ('case_a.yaml', ['wall.stiffness=10000.0'], 30.0),
}


@pytest.mark.parametrize('law', ['collocated_pd', 'lqr_impedance'])
@pytest.mark.parametrize('name', list(BASELINES))
def test_the_baseline_laws_run_compiled_bit_identical_to_run_batch(law, name):
    """The built-in baselines on their compiled copies (runs/compiled_laws.py)."""
    file, sets, duration = BASELINES[name]
    fast = same_as_run_batch(file, [f'controller.law={law}', 'validation.strict=false', *sets],
                             duration)
    hand_backs = fast.run.metadata['hand_backs']
    # Compiled, not handed back: the first instant of the law that starts from the
    # measurement, the detection and the staged switch, and a plant stop at most.
    assert hand_backs['law_start'] == (law == 'collocated_pd')
    assert sum(hand_backs.values()) <= 4
    if name == 'gate hits' and law == 'lqr_impedance':
        assert fast.run.metadata['refused_commands'] > 100
    if name == 'stiff wall' and law == 'collocated_pd':
        assert fast.exit_code == 1 and 'plant stopped' in fast.reason
        assert fast.run.metadata['refused_commands'] > 100
    if name == 'contact events':
        assert fast.run.metadata['compiled_contact_changes'] >= 3

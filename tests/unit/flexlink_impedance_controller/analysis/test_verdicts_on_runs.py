"""The verdicts on the runs a control engineer would look at first (issue: verdicts that
cannot lie), each against a second method written here.

The runs come from the compiled engine (``fast.run_fast``, bit-identical RunData to
``batch.run_batch``: tests/test_fast.py), one per module for the tests that share it; the
40 s runs are marked ``slow``. The second methods: ``envelope_reference.damped_sine_rate``
(a non-linear least-squares damped sinusoid) for rates, counts and maxima taken from the
arrays directly for separations and deviations.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from support.envelope_reference import damped_sine_rate
from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.analysis.claims import claims, Verdict
from flexlink_impedance_controller.runs.compiled_engine import run_fast
from flexlink_impedance_controller.analysis.metrics import summarize
from flexlink_impedance_controller.analysis.report import report_text
from flexlink_impedance_controller.runs.folder import json_ready
from flexlink_impedance_controller.runs.data import run_setup
from flexlink_impedance_controller.scenario.schema import load_scenario

SCENARIOS = Path(__file__).resolve().parents[4] / 'scenarios'
WALL = 0.16


def analysed(name, sets=(), duration=None):
    result = run_fast(load_scenario(SCENARIOS / f'{name}.yaml'), sets, duration)
    summary = summarize(result.run)
    return result.run, summary, {c['id']: c for c in claims(result.run, summary)}


def second_rate(run, envelope, signal):
    """The damped-sinusoid fit's growth rate over the span the estimator fitted."""
    start, end = envelope['fit_span_s']
    half = 0.5 / envelope['frequency_hz']
    window = (run.t >= start - half) & (run.t <= end + half)
    y = run.q[window, 0] if signal == 'q_1' else run.x[window] - WALL
    return damped_sine_rate(run.t[window], y, envelope['frequency_hz'])


def final_separations(run, summary):
    start, end = summary['final_window_data_s']
    contact = run.force[(run.t >= start) & (run.t <= end)] > 0.0
    return int(np.count_nonzero(contact[:-1] & ~contact[1:]))


def contact_peaks(run):
    """The largest force of each contact interval."""
    contact = run.force > 0.0
    edges = np.flatnonzero(np.diff(contact.astype(int)))
    bounds = np.split(np.arange(run.t.size), edges + 1)
    return [float(run.force[b].max()) for b in bounds if contact[b[0]]]


@pytest.fixture(scope='module')
def case_c_k8():
    return analysed('case_c_k8')


def test_case_c_k8_5_s_is_growing(case_c_k8):
    run, summary, claim = case_c_k8
    # What the issue saw: the first-mode oscillation and the force peaks grow.
    contact = run.t >= summary['contact_time_s']
    first = contact & (run.t <= summary['contact_time_s'] + 0.5)
    assert np.ptp(run.q[first, 0]) == pytest.approx(0.0194, abs=1e-4)
    assert np.ptp(run.q[run.t >= 4.5, 0]) == pytest.approx(0.0828, abs=1e-4)
    peaks = contact_peaks(run)
    assert len(peaks) == 4 and np.all(np.diff(peaks) > 0.3)
    assert summary['stability'] == 'growing' and summary['stable'] is False
    envelope = summary['phases']['contact']['envelopes']['q_1']
    assert envelope['trend'] == 'growing'
    # The decay rate has its sign in its name: negative while the envelope grows.
    rate = summary['q1_decay_rate_per_s']
    assert rate == envelope['decay_rate_per_s'] < 0
    assert summary['q1_decay_rate_ci_per_s'][1] < 0
    assert -rate == pytest.approx(second_rate(run, envelope, 'q_1'), rel=0.05)
    tip = summary['phases']['contact']['envelopes']['tip']
    assert -tip['decay_rate_per_s'] == pytest.approx(second_rate(run, tip, 'tip'), rel=0.1)
    # Not settled, 47 mm off the wall, and a longer run would not help.
    assert summary['settled'] is False
    assert summary['final_penetration_m'] == pytest.approx(-0.0473, abs=1e-4)
    assert 'not in contact at 501 of 501 samples' in summary['settle']['reason']
    assert 'does not decay (growing): a longer run will not settle' in \
        summary['settle']['reason']
    # Not case (a): the soft-wall claim is not tested; the steady state is not reached.
    assert claim['soft_wall_contact']['verdict'] == Verdict.NOT_TESTED
    assert 'impedance.stiffness = 8.0 (paper: 12.5)' in claim['soft_wall_contact']['measured']
    assert claim['steady_state']['verdict'] == Verdict.NOT_REPRODUCED


def test_both_engines_feed_the_same_analysis(case_c_k8):
    run, summary, _ = case_c_k8
    reference = run_batch(load_scenario(SCENARIOS / 'case_c_k8.yaml')).run
    assert json.dumps(json_ready(summarize(reference))) == json.dumps(json_ready(summary))


@pytest.mark.slow
def test_case_c_k8_40_s_diverges():
    run, summary, _ = analysed('case_c_k8', duration=40.0)
    assert summary['stability'] == 'diverged' and summary['stable'] is False
    assert 'state left the bound 1000' in summary['stability_reason']
    assert summary['duration_s'] == pytest.approx(25.761)
    envelope = summary['phases']['contact']['envelopes']['q_1']
    assert envelope['trend'] == 'growing'
    assert -envelope['decay_rate_per_s'] == pytest.approx(second_rate(run, envelope, 'q_1'),
                                                          rel=0.06)
    assert max(contact_peaks(run)) > 1000.0  # the force the growth reached


def test_case_a_against_10000_n_per_m_chatters():
    run, summary, claim = analysed('case_a', ['wall.stiffness=10000'], 10.0)
    assert summary['separations'] == 106
    counted = final_separations(run, summary)
    assert counted >= 10
    assert summary['phases']['contact']['final_separations'] == counted
    assert summary['stability'] == 'limit cycle' and summary['stable'] is False
    assert f'contact is lost {counted} times in the final 1 s' in summary['stability_reason']
    # Bounded: no envelope grows, the force peaks of the last second stay below 1 N.
    assert all(e['trend'] != 'growing'
               for e in summary['phases']['contact']['envelopes'].values())
    assert max(contact_peaks(run)[-10:]) < 1.0
    assert summary['settled'] is False
    for name in ('soft_wall_contact', 'stiff_wall_contact'):
        assert claim[name]['verdict'] == Verdict.NOT_TESTED
        assert 'wall.stiffness = 10000.0' in claim[name]['measured']


def test_case_a_5_s_is_not_settled_and_says_how_long_to_run():
    run, summary, claim = analysed('case_a')
    assert summary['stability'] == 'stable' and summary['settled'] is False
    settle = summary['settle']
    start, end = summary['final_window_data_s']
    window = (run.t >= start) & (run.t <= end)
    force = summary['predicted_force_n']
    assert settle['force_deviation'] == pytest.approx(
        np.max(np.abs(run.force[window] - force)) / force, rel=1e-12)
    assert settle['suggested_duration_s'] == 25.0
    assert claim['soft_wall_contact']['verdict'] == Verdict.DOES_NOT_HOLD  # 5 separations
    assert claim['steady_state']['verdict'] == Verdict.NOT_REPRODUCED
    # The suggested duration settles it.
    _, longer, claim = analysed('case_a', duration=settle['suggested_duration_s'])
    assert longer['settled'] is True
    assert claim['steady_state']['verdict'] == Verdict.HOLDS


@pytest.mark.slow
@pytest.mark.parametrize('name, decay, signal', [('case_a', 0.222, 'q_1'),
                                                 ('case_b', 1.11, 'tip'),
                                                 ('case_a_tuned', 0.619, 'q_1')])
def test_40_s_cases_settle(name, decay, signal):
    run, summary, claim = analysed(name, duration=40.0)
    assert summary['stability'] == 'stable' and summary['stable'] is True
    assert summary['settled'] is True
    assert summary['phases']['contact']['final_separations'] == final_separations(run, summary)
    assert final_separations(run, summary) == 0
    envelope = summary['phases']['contact']['envelopes'][signal]
    assert envelope['trend'] == 'decaying'
    assert envelope['decay_rate_per_s'] == pytest.approx(decay, rel=0.01)
    assert envelope['decay_rate_per_s'] == pytest.approx(-second_rate(run, envelope, signal),
                                                         rel=0.01)
    # Settled: every sample of the final window within 2 % of eqs. 69-71.
    start, end = summary['final_window_data_s']
    window = (run.t >= start) & (run.t <= end)
    penetration = summary['predicted_penetration_m']
    assert np.max(np.abs(run.x[window] - WALL - penetration)) / penetration == \
        pytest.approx(summary['settle']['penetration_deviation'], rel=1e-9)
    assert summary['settle']['penetration_deviation'] < 0.02
    assert claim['steady_state']['verdict'] == Verdict.HOLDS
    if name == 'case_a':
        assert claim['soft_wall_contact']['verdict'] == Verdict.DOES_NOT_HOLD  # 5 bounces
        assert claim['free_tracking']['verdict'] == Verdict.DOES_NOT_HOLD  # 4.4 mm RMS
    elif name == 'case_b':
        assert claim['stiff_wall_contact']['verdict'] == Verdict.HOLDS
    else:  # tuned: not the paper's vibration poles, so not the paper's claims
        for identifier in ('free_tracking', 'contact_time', 'soft_wall_contact'):
            assert claim[identifier]['verdict'] == Verdict.NOT_TESTED


def test_report_starts_with_the_set_up():
    sets = ['impedance.damping=1.9', 'control.delay_steps=1']
    result = run_batch(load_scenario(SCENARIOS / 'case_a.yaml'), sets, 0.2,
                       plant_sets=['beam.tip_mass=0.5'])
    run = result.run
    summary = summarize(run)
    setup = run_setup(run)
    lines = report_text(summary, claims(run, summary), {}, setup).splitlines()
    assert lines[:5] == ['# Run report: case_a', '', '## Set-up', '', '| | |']
    table = dict(line.strip('| ').split(' | ', 1) for line in lines[6:lines.index('', 6)])
    assert table['duration'] == '0.2 s simulated (data 0.000 to 0.200 s)'
    assert table['wall'] == 'x_wall = 0.16 m, k_e = 100 N/m, c_e = 0 N s/m'
    assert table['plant.step'] == '0.001 s' and table['control.period'] == '0.001 s'
    assert table['command delay'].startswith('control.delay_steps = 1')
    assert table['--set'] == 'impedance.damping = 1.9, control.delay_steps = 1'
    assert table['--plant-set'] == 'beam.tip_mass = 0.5'
    assert table['free gains'].startswith('M = 0.06 kg, C = 1.9 N s/m, K = 16 N/m')
    assert table['contact gains'].startswith('M = 0.06 kg, C = 1.9 N s/m, K = 12.5 N/m')
    # The poles the gains ask for: the impedance roots and the paper's rule.
    impedance = sorted(np.roots([0.06, 1.9, 12.5]).real)
    assert table['contact sliding poles [rad/s]'].startswith(
        f'impedance {impedance[0]:.4g}, {impedance[1]:.4g}; vibration -0.04806 +/- 4.002j')
    # The same set-up from the run's effective scenario as a bag would carry it.
    assert setup.plant == result.plant_values
    assert setup.free == result.controller_values
    assert setup.plant['beam.tip_mass'] == 0.5 and setup.free['beam.tip_mass'] != 0.5
    assert not math.isnan(summary['duration_s'])

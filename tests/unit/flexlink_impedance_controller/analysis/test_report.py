"""Tests of the run analysis on synthetic data with known answers."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexlink_impedance_controller.runs.data import RunData, run_columns
from flexlink_impedance_controller.analysis.metrics import summarize, comparison_numbers
from flexlink_impedance_controller.analysis.claims import claims, Verdict, VERDICTS
from flexlink_impedance_controller.analysis.report import write_report, write_csv
from flexlink_impedance_controller.analysis.figures import write_overlay, FIGURE_QUANTITIES
from flexlink_impedance_controller.runs.folder import write_summary

SCENARIO_DIR = Path(__file__).resolve().parents[4] / 'scenarios'
STEP_S = 0.001
WALL = 0.16
CONTACT_T = 1.6


def scenario_document(name='case_a'):
    return yaml.safe_load((SCENARIO_DIR / f'{name}.yaml').read_text())


def synthetic_run(k_e=100.0, stiffness=12.5, decay_rate=3.0, tracking_offset=0.0,
                  steady_scale=1.0, name='case_a', n_modes=2, duration=5.0):
    """Ramp to the wall, contact at 1.6 s, exponential settling to the eq. 69-71 state; q_1
    rings at 25 rad/s decaying at 2 1/s in free motion, at 20 rad/s and ``decay_rate`` in
    contact, and the tip rings with it (1e-6 m) in free motion."""
    t = np.arange(0.0, duration + STEP_S / 2, STEP_S)
    depth = 0.02
    penetration = steady_scale * stiffness * depth / (stiffness + k_e)
    free = t < CONTACT_T
    after = t - CONTACT_T
    ringing = np.exp(-2.0 * t) * np.sin(25.0 * t)
    x_d = np.where(t < CONTACT_T + 0.012, 0.08 + 0.05 * t, WALL + depth)
    x = np.where(free, 0.08 + 0.05 * t - tracking_offset + 1e-6 * ringing,
                 WALL + penetration * (1.0 - np.exp(-30.0 * np.clip(after, 0, None))))
    x[free & (x > WALL)] = WALL
    force = np.clip(k_e * (x - WALL), 0.0, None)
    q = np.zeros((t.size, n_modes))
    q1_final = 0.001
    q[:, 0] = np.where(free, 0.002 * ringing,
                       q1_final + 0.01 * np.exp(-decay_rate * np.clip(after, 0, None))
                       * np.cos(20.0 * after))
    if n_modes > 1:
        q[:, 1] = 1e-4 * np.exp(-t) * np.sin(50 * t)
    document = scenario_document(name)
    document['plant']['wall.stiffness'] = k_e
    document['contact']['gains']['impedance.stiffness'] = stiffness
    return RunData(t=t, theta=x / 0.9, theta_dot=np.gradient(x, t) / 0.9, q=q,
                   q_dot=np.gradient(q, t, axis=0), x=x, x_dot=np.gradient(x, t), force=force,
                   u=np.sin(t), x_d=x_d,
                   events=[{'time_s': CONTACT_T + 0.012, 'what': 'contact_desired',
                            'accepted': 'true', 'reason': 'force'}],
                   metadata={'scenario': document})


def test_comparison_numbers_of_the_report_and_the_tuner():
    # One reduction for the report's paper-rule comparison and the tuner's confirming runs.
    run = synthetic_run()
    summary = summarize(run)
    numbers = comparison_numbers(run, summary)
    assert list(numbers) == ['separations', 'q1_decay_rate_per_s', 'peak_force_n',
                             'max_abs_command', 'final_force_n', 'predicted_force_n',
                             'force_relative_error', 'settled', 'stable', 'stability']
    assert numbers['peak_force_n'] == float(np.max(run.force))
    assert numbers['settled'] is summary['settled'] is True
    # A run with a force sample that is not finite has no peak force: None, as the tuner
    # always wrote it (the report used to give the largest finite sample).
    force = run.force.copy()
    force[100] = np.nan
    broken = dataclasses.replace(run, force=force)
    assert comparison_numbers(broken, summarize(broken))['peak_force_n'] is None


def by_id(claim_list):
    return {c['id']: c for c in claim_list}


def test_contact_time_and_detected_time():
    summary = summarize(synthetic_run())
    assert summary['contact_time_s'] == pytest.approx(CONTACT_T + STEP_S, abs=1.5 * STEP_S)
    assert summary['contact_detected_time_s'] == pytest.approx(1.612)
    assert summary['steps'] == 5001
    assert summary['duration_s'] == pytest.approx(5.0)


def test_known_steady_state_gives_predicted_values():
    for k_e, stiffness in ((100.0, 12.5), (1000.0, 12.5), (100.0, 8.0)):
        summary = summarize(synthetic_run(k_e=k_e, stiffness=stiffness))
        expected_penetration = stiffness * 0.02 / (stiffness + k_e)
        assert summary['predicted_penetration_m'] == pytest.approx(expected_penetration,
                                                                   rel=1e-12)
        assert summary['predicted_force_n'] == pytest.approx(k_e * expected_penetration,
                                                             rel=1e-12)
        assert summary['final_penetration_m'] == pytest.approx(expected_penetration, rel=1e-9)
        assert summary['final_force_n'] == pytest.approx(k_e * expected_penetration, rel=1e-9)
        assert abs(summary['penetration_relative_error']) < 1e-9
        assert abs(summary['force_relative_error']) < 1e-9
        assert summary['settled']
        assert summary['contact_impedance_stiffness_n_per_m'] == stiffness


def test_steady_state_claim_holds_and_fails():
    run = synthetic_run()
    assert by_id(claims(run, summarize(run)))['steady_state']['verdict'] == Verdict.HOLDS
    run = synthetic_run(steady_scale=1.1)
    summary = summarize(run)
    assert summary['penetration_relative_error'] == pytest.approx(0.1, rel=1e-6)
    claim = by_id(claims(run, summary))['steady_state']
    assert claim['verdict'] == Verdict.DOES_NOT_HOLD
    assert '0.1' in claim['measured']


def test_decay_rate_of_exponentially_decaying_q1():
    for rate in (2.0, 5.0):
        summary = summarize(synthetic_run(decay_rate=rate))
        assert summary['q1_decay_rate_per_s'] == pytest.approx(rate, rel=0.01)
        low, high = summary['q1_decay_rate_ci_per_s']
        assert low < summary['q1_decay_rate_per_s'] < high
        assert summary['q1_decay_phase'] == 'contact'
        contact = summary['phases']['contact']
        assert contact['envelopes']['q_1']['trend'] == 'decaying'
        assert contact['envelopes']['q_1']['frequency_hz'] == pytest.approx(20 / (2 * np.pi),
                                                                            rel=0.02)
        # The tip settles without ringing at 30 1/s: judged on that approach.
        assert contact['envelopes']['tip']['decay_rate_per_s'] == pytest.approx(30.0, rel=1e-3)
        free = summary['phases']['free']
        assert free['envelopes']['q_1']['decay_rate_per_s'] == pytest.approx(2.0, rel=0.02)
        assert summary['stability'] == 'stable' and summary['stable'] is True
        assert summary['contact_vibration']['q1_ptp_first'] > 10 * \
            summary['contact_vibration']['q1_ptp_last']


def test_growing_vibration_is_unstable():
    run = synthetic_run(decay_rate=-0.5)
    summary = summarize(run)
    # Positive = decaying: a growing envelope has a negative decay rate, from the same fit.
    assert summary['q1_decay_rate_per_s'] == pytest.approx(-0.5, rel=0.01)
    assert summary['q1_decay_rate_ci_per_s'][1] < 0
    assert summary['stability'] == 'growing' and summary['stable'] is False
    assert summary['stability_phase'] == 'contact'
    assert 'q_1 growing: grows at 0.5' in summary['stability_reason']
    assert by_id(claims(run, summary))['soft_wall_contact']['verdict'] == Verdict.DOES_NOT_HOLD


def test_separations_on_force_trace_with_two_losses():
    run = synthetic_run()
    force = np.zeros_like(run.t)
    force[(run.t > 1.0) & (run.t < 1.5)] = 0.2   # first contact
    force[(run.t > 2.0) & (run.t < 2.5)] = 0.2   # back after loss 1
    force[run.t > 3.0] = 0.2                      # back after loss 2, held to the end
    run.force = force
    summary = summarize(run)
    assert summary['separations'] == 2
    assert summary['contact_time_s'] == pytest.approx(1.001)
    run.force = np.zeros_like(run.t)
    assert summarize(run)['separations'] == 0
    assert summarize(run)['contact_time_s'] is None


def test_tracking_rms():
    summary = summarize(synthetic_run(tracking_offset=0.001))
    assert summary['tracking_rms_m'] == pytest.approx(0.001, rel=1e-3)
    run = synthetic_run(tracking_offset=0.02)
    assert by_id(claims(run, summarize(run)))['free_tracking']['verdict'] == Verdict.DOES_NOT_HOLD
    run = synthetic_run()
    assert by_id(claims(run, summarize(run)))['free_tracking']['verdict'] == Verdict.HOLDS


def test_claims_vocabulary_and_untested_claims():
    run = synthetic_run()
    claim_list = claims(run, summarize(run))
    assert all(c['verdict'] in VERDICTS for c in claim_list)
    # Written as the plain text of the verdict (summary.json, report.md, YAML-safe).
    assert {type(c['verdict']) for c in claim_list} == {str}
    assert all(c['claim'] and c['measured'] for c in claim_list)
    claim_map = by_id(claim_list)
    assert claim_map['pole_limit']['verdict'] == Verdict.NOT_TESTED
    assert claim_map['soft_wall_contact']['verdict'] == Verdict.HOLDS
    assert claim_map['stiff_wall_contact']['verdict'] == Verdict.NOT_TESTED
    assert claim_map['contact_time']['verdict'] == Verdict.HOLDS


def test_stiff_wall_claims_need_a_reference_run():
    soft = synthetic_run()
    stiff = synthetic_run(k_e=1000.0, name='case_b', decay_rate=1.0)
    stiff.q[:, 0] *= 2.0
    stiff_summary = summarize(stiff)
    claim_map = by_id(claims(stiff, stiff_summary))
    assert claim_map['stiff_wall_contact']['verdict'] == Verdict.HOLDS
    assert claim_map['stiff_wall_larger_errors']['verdict'] == Verdict.NOT_TESTED
    assert claim_map['soft_wall_contact']['verdict'] == Verdict.NOT_TESTED
    compared = by_id(claims(stiff, stiff_summary, compare_to={'case_a': summarize(soft)}))
    assert compared['stiff_wall_larger_errors']['verdict'] == Verdict.HOLDS
    reversed_ = by_id(claims(stiff, stiff_summary,
                             compare_to={'case_a': summarize(synthetic_run(decay_rate=0.1))}))
    assert reversed_['stiff_wall_larger_errors']['verdict'] in (Verdict.HOLDS,
                                                                Verdict.DOES_NOT_HOLD)


def test_no_contact_run():
    run = synthetic_run()
    run.force = np.zeros_like(run.t)
    summary = summarize(run)
    assert summary['contact_time_s'] is None and not summary['settled']
    assert summary['settle']['in_contact'] is False
    claim_map = by_id(claims(run, summary))
    assert claim_map['soft_wall_contact']['verdict'] == Verdict.NOT_REPRODUCED
    assert claim_map['steady_state']['verdict'] == Verdict.NOT_TESTED


def test_nan_run_is_unstable():
    run = synthetic_run()
    run.x[-10:] = np.nan
    summary = summarize(run)
    assert summary['stability'] == 'diverged' and summary['stable'] is False
    assert 'state not finite from t = 4.991 s' in summary['stability_reason']
    assert not summary['settled']
    assert summary['settle']['reason'] == 'state not finite in the final window'


def test_claims_are_judged_on_their_own_set_up():
    # Case (c) with K = 8: the case (a) claim is not tested, and says why.
    run = synthetic_run(stiffness=8.0, name='case_c_k8')
    claim = by_id(claims(run, summarize(run)))
    assert claim['soft_wall_contact']['verdict'] == Verdict.NOT_TESTED
    assert claim['soft_wall_contact']['measured'] == (
        "not case (a)'s set-up: contact impedance.stiffness = 8.0 (paper: 12.5)")
    assert claim['steady_state']['verdict'] == Verdict.HOLDS  # eqs. 69-71 hold for any K
    assert 'K = 8 N/m, k_e = 100 N/m, d = 20 mm' in claim['steady_state']['claim']
    # The tuned case (a): its vibration poles are not the paper's rule.
    run = synthetic_run(name='case_a_tuned')
    claim = by_id(claims(run, summarize(run)))
    for name in ('free_tracking', 'contact_time', 'soft_wall_contact'):
        assert claim[name]['verdict'] == Verdict.NOT_TESTED
        assert 'vibration.poles = [-2.4233, 6.9636, -10.067, 3.3763]' in claim[name]['measured']
    # A wall of 10,000 N/m is neither case.
    run = synthetic_run(k_e=10000.0)
    claim = by_id(claims(run, summarize(run)))
    assert 'wall.stiffness = 10000.0 (paper: 100.0)' in claim['soft_wall_contact']['measured']
    assert 'wall.stiffness = 10000.0 (paper: 1000.0)' in claim['stiff_wall_contact']['measured']
    # No scenario: the set-up is unknown, nothing of the paper's is tested.
    run.metadata = {}
    claim = by_id(claims(run, summarize(run)))
    assert claim['soft_wall_contact']['verdict'] == Verdict.NOT_TESTED
    assert 'set-up unknown' in claim['soft_wall_contact']['measured']


def test_write_report(tmp_path):
    run = synthetic_run()
    summary = summarize(run)
    claim_list = claims(run, summary)
    paths = write_report(tmp_path / 'run', run, summary, claim_list)
    for stem in ('theta', 'theta_dot', 'q_1', 'q_2', 'tip_position', 'contact_force',
                 'overview'):
        path = tmp_path / 'run' / f'{stem}.png'
        assert path.exists() and path.stat().st_size > 1000
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    report = (tmp_path / 'run' / 'report.md').read_text()
    assert report.splitlines()[2] == '## Set-up'  # the report starts with the set-up
    assert '| claim | measured | verdict |' in report
    assert '- **stable** (contact phase: no envelope grows' in report
    for claim in claim_list:
        assert claim['claim'] in report
    assert '**holds**' in report and '**not tested by this run**' in report
    assert 'Incomplete data' not in report
    assert not (tmp_path / 'run' / 'summary.json').exists()  # one writer: write_summary
    document = write_summary(tmp_path / 'run', dict(summary, nothing=float('nan')),
                             claim_list, 0, 'done', 'batch', 1.5)
    stored = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert stored == document
    assert stored['separations'] == summary['separations'] and stored['nothing'] is None
    assert len(stored['claims']) == len(claim_list) and stored['exit_code'] == 0
    assert paths['report'].name == 'report.md'


def test_report_names_the_missing_data(tmp_path):
    # A bag salvaged by flexlink bag repair: its missing time ranges head the report.
    run = synthetic_run()
    run.metadata['gaps'] = [(1.25, 1.5)]
    summary = summarize(run)
    assert summary['data_gaps_s'] == [[1.25, 1.5]]
    write_report(tmp_path, run, summary, claims(run, summary))
    report = (tmp_path / 'report.md').read_text().splitlines()
    verdicts = report.index('## Verdicts')
    assert report[verdicts - 2] == ('**Incomplete data: the verdicts below are on a bag with '
                                    'plant steps missing (1.250 to 1.500 s).**')


def test_single_mode_run_skips_q2(tmp_path):
    run = synthetic_run(n_modes=1)
    paths = write_report(tmp_path, run, summarize(run), claims(run, summarize(run)))
    assert 'q_2' not in paths
    assert (tmp_path / 'overview.png').stat().st_size > 1000


def test_write_overlay(tmp_path):
    runs = {'K = 8': synthetic_run(stiffness=8.0, name='case_c_k8'),
            'K = 15': synthetic_run(stiffness=15.0, name='case_c_k15')}
    paths = write_overlay(tmp_path, runs)
    assert len(paths) == len(FIGURE_QUANTITIES) + 1
    for path in paths.values():
        assert path.name.startswith('overlay_') and path.stat().st_size > 1000
    with pytest.raises(ValueError):
        write_overlay(tmp_path, {})


def test_write_csv_full_precision_with_units(tmp_path):
    run = synthetic_run()
    paths = write_csv(tmp_path, {'run': run_columns(run), 'small': {'a': [1, 2], 'b': [3, 4]},
                                 'stamps': {'log_time [ns]': np.array([1734567890123456789,
                                                                       1734567890123456790])}})
    lines = paths['run'].read_text().splitlines()
    header = lines[0].split(',')
    assert header[:4] == ['t [s]', 'theta [rad]', 'theta_dot [rad/s]', 'tau [N m]']
    assert 'x [m]' in header and 'force [N]' in header and 'u [rad/s^2]' in header
    assert 'q_1 [m kg^0.5]' in header and 'q_dot_2 [m kg^0.5/s]' in header
    # Times with 9 decimals (the ns grid), every other value reading back to the same double.
    assert lines[1723].split(',')[0] == '1.722000000'
    data = np.loadtxt(paths['run'], delimiter=',', skiprows=1)
    np.testing.assert_array_equal(data[:, header.index('x [m]')], run.x)
    np.testing.assert_array_equal(data[:, header.index('q_1 [m kg^0.5]')], run.q[:, 0])
    np.testing.assert_array_equal(data[:, 0], np.round(run.t, 9))
    assert paths['small'].read_text() == 'a,b\n1,3\n2,4\n'
    assert paths['stamps'].read_text().splitlines()[1:] == ['1734567890123456789',
                                                            '1734567890123456790']
    with pytest.raises(ValueError, match='different lengths'):
        write_csv(tmp_path, {'bad': {'a': [1, 2], 'b': [1]}})


def test_rundata_checks():
    run = synthetic_run()
    with pytest.raises(ValueError, match='strictly increasing'):
        RunData(t=run.t[::-1], theta=run.theta, theta_dot=run.theta_dot, q=run.q,
                q_dot=run.q_dot, x=run.x, x_dot=run.x_dot, force=run.force)
    with pytest.raises(ValueError, match='theta must have shape'):
        RunData(t=run.t, theta=run.theta[:-1], theta_dot=run.theta_dot, q=run.q,
                q_dot=run.q_dot, x=run.x, x_dot=run.x_dot, force=run.force)
    minimal = RunData(t=run.t, theta=run.theta, theta_dot=run.theta_dot, q=run.q,
                      q_dot=run.q_dot, x=run.x, x_dot=run.x_dot, force=run.force)
    assert np.all(np.isnan(minimal.u)) and minimal.n_modes == 2
    summary = summarize(minimal)
    assert summary['max_abs_command'] is None
    assert summary['predicted_force_n'] is None
    with pytest.raises(TypeError):
        summarize({'t': [0, 1]})


def _without(run, keep, gaps):
    """``run`` with only the samples in ``keep``, the missing ranges named as bag gaps."""
    return RunData(t=run.t[keep], theta=run.theta[keep], theta_dot=run.theta_dot[keep],
                   q=run.q[keep], q_dot=run.q_dot[keep], x=run.x[keep], x_dot=run.x_dot[keep],
                   force=run.force[keep], u=run.u[keep], x_d=run.x_d[keep], events=run.events,
                   metadata=dict(run.metadata, gaps=gaps))


def test_a_bag_that_lost_its_first_second():
    # A repaired bag whose first file was lost: data from 1 to 5 s of a 5 s run.
    run = synthetic_run()
    cut = _without(run, run.t >= 1.0, [(0.0, 1.0)])
    summary = summarize(cut)
    assert summary['duration_s'] == 5.0 and summary['data_span_s'] == [1.0, 5.0]
    assert summary['tracking_span_s'][0] == 1.0  # not "from 0.2 s"
    claim = by_id(claims(cut, summary))['free_tracking']
    assert 'from 1.000 to 1.600 s' in claim['measured']
    assert summary['final_window_data_s'] == [4.5, 5.0] and summary['final_window_complete']


def test_the_final_window_does_not_straddle_a_gap():
    run = synthetic_run()
    holed = _without(run, (run.t < 4.6) | (run.t > 4.8), [(4.599, 4.801)])
    summary = summarize(holed)
    assert summary['final_window_s'] == pytest.approx(0.5)
    assert summary['final_window_data_s'] == [pytest.approx(4.801), 5.0]
    assert summary['final_window_complete'] is False
    assert summary['settle']['window_s'] == summary['final_window_data_s']
    # The last steps missing: the window is the run's last 10 %, its data stop at the gap.
    short = _without(run, run.t <= 4.7, [(4.7, 5.0)])
    summary = summarize(short)
    assert summary['duration_s'] == 5.0
    assert summary['final_window_data_s'] == [pytest.approx(4.5), pytest.approx(4.7)]
    assert summary['final_window_complete'] is False

"""Tests of analysis.metrics (``summarize``, ``comparison_numbers``) on synthetic runs with
known answers (tests/support/synthetic_runs.py)."""

import dataclasses

import numpy as np
import pytest

from support.synthetic_runs import (
    by_id, CONTACT_T, STEP_S, synthetic_run, without_samples)
from flexlink_impedance_controller.analysis.claims import claims, Verdict
from flexlink_impedance_controller.analysis.metrics import comparison_numbers, summarize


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


def test_nan_run_is_unstable():
    run = synthetic_run()
    run.x[-10:] = np.nan
    summary = summarize(run)
    assert summary['stability'] == 'diverged' and summary['stable'] is False
    assert 'state not finite from t = 4.991 s' in summary['stability_reason']
    assert not summary['settled']
    assert summary['settle']['reason'] == 'state not finite in the final window'


def test_a_bag_that_lost_its_first_second():
    # A repaired bag whose first file was lost: data from 1 to 5 s of a 5 s run.
    run = synthetic_run()
    cut = without_samples(run, run.t >= 1.0, [(0.0, 1.0)])
    summary = summarize(cut)
    assert summary['duration_s'] == 5.0 and summary['data_span_s'] == [1.0, 5.0]
    assert summary['tracking_span_s'][0] == 1.0  # not "from 0.2 s"
    claim = by_id(claims(cut, summary))['free_tracking']
    assert 'from 1.000 to 1.600 s' in claim['measured']
    assert summary['final_window_data_s'] == [4.5, 5.0] and summary['final_window_complete']


def test_the_final_window_does_not_straddle_a_gap():
    run = synthetic_run()
    holed = without_samples(run, (run.t < 4.6) | (run.t > 4.8), [(4.599, 4.801)])
    summary = summarize(holed)
    assert summary['final_window_s'] == pytest.approx(0.5)
    assert summary['final_window_data_s'] == [pytest.approx(4.801), 5.0]
    assert summary['final_window_complete'] is False
    assert summary['settle']['window_s'] == summary['final_window_data_s']
    # The last steps missing: the window is the run's last 10 %, its data stop at the gap.
    short = without_samples(run, run.t <= 4.7, [(4.7, 5.0)])
    summary = summarize(short)
    assert summary['duration_s'] == 5.0
    assert summary['final_window_data_s'] == [pytest.approx(4.5), pytest.approx(4.7)]
    assert summary['final_window_complete'] is False

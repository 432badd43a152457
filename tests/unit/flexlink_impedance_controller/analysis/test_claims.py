"""Tests of analysis.claims: the paper's claims, each judged on a run of its own set-up
(synthetic runs with known answers: tests/support/synthetic_runs.py)."""

import numpy as np
import pytest

from support.synthetic_runs import by_id, SCENARIO_DIR, synthetic_run
from flexlink_impedance_controller.analysis.claims import (
    claims, format_number, setup_differences, Verdict, VERDICTS)
from flexlink_impedance_controller.analysis.metrics import summarize
from flexlink_impedance_controller.runs.data import run_setup
from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.scenario.schema import load_scenario

CASE_A = SCENARIO_DIR / 'case_a.yaml'


def test_steady_state_claim_holds_and_fails():
    run = synthetic_run()
    assert by_id(claims(run, summarize(run)))['steady_state']['verdict'] == Verdict.HOLDS
    run = synthetic_run(steady_scale=1.1)
    summary = summarize(run)
    assert summary['penetration_relative_error'] == pytest.approx(0.1, rel=1e-6)
    claim = by_id(claims(run, summary))['steady_state']
    assert claim['verdict'] == Verdict.DOES_NOT_HOLD
    assert '0.1' in claim['measured']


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


def test_the_papers_claims_are_not_tested_on_another_laws_run():
    run = run_batch(load_scenario(CASE_A), ['controller.law=collocated_pd',
                                            'validation.strict=false'], 0.5).run
    # The claims about the paper's law; the steady state of eqs. 69-71 is the target
    # impedance's, judged for any law (not reached in this short run).
    about_the_law = {'free_tracking', 'contact_time', 'soft_wall_contact',
                     'stiff_wall_contact'}
    found = [c for c in claims(run, summarize(run)) if c['id'] in about_the_law]
    assert len(found) == 4
    for claim in found:
        assert claim['verdict'] == Verdict.NOT_TESTED.value
        assert "controller.law = 'collocated_pd' (paper: 'sliding_mode')" in claim['measured']


def test_format_number_significant_digits_unit_and_unknown():
    assert format_number(0.22222222, 'N') == '0.2222 N'
    assert format_number(12345.6, digits=3) == '1.23e+04'
    assert format_number(3) == '3'
    assert format_number(None, 'm') == format_number(float('nan'), 'm') == 'n/a'
    assert format_number(float('inf')) == 'n/a'


def test_setup_differences_name_each_value_that_is_not_the_papers():
    paper = run_setup(synthetic_run())
    assert setup_differences(paper, ('free', 'contact'), wall_stiffness=100.0) == []
    assert setup_differences(paper, ('free', 'contact'), wall_stiffness=1000.0) == [
        'wall.stiffness = 100.0 (paper: 1000.0)']
    softer = run_setup(synthetic_run(stiffness=8.0))
    assert setup_differences(softer, ('free',)) == []  # the free phase is the paper's
    assert setup_differences(softer, ('contact',)) == [
        'contact impedance.stiffness = 8.0 (paper: 12.5)']
    tuned = setup_differences(run_setup(synthetic_run(name='case_a_tuned')), ('contact',))
    assert tuned == ['contact vibration.poles = [-2.4233, 6.9636, -10.067, 3.3763] (paper: '
                     'the rule -alpha_v zeta_i omega_i +/- j omega_i)']

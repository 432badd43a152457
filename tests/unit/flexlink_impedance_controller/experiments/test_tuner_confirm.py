"""Tests of experiments.tuner_confirm: the tuner's confirming runs on a perturbed plant and the
ideal target impedance against the wall."""

import math

import numpy as np
import pytest

from support.scenario_files import tuned_poles
from flexlink_impedance_controller.analysis.metrics import comparison_numbers, summarize
from flexlink_impedance_controller.experiments.margins import problem_for_scenarios
from flexlink_impedance_controller.experiments.tuner_confirm import (
    confirm_candidate, ideal_target_contact, run_plant_perturbed, softest_corner)
from flexlink_impedance_controller.runs.reference_engine import run_batch

#: Tip mass +10 %, EI -10 %: the softest corner, in the plant only.
SOFT_PLANT = {'beam.tip_mass': 0.66 * 1.1, 'beam.youngs_modulus': 2.06e11 * 0.9}


def test_plant_only_perturbation_paper_rule_grows_tuned_settles(case_a):
    tuned, _ = tuned_poles('case_a_tuned.yaml')

    def window_ptp(run, start, stop):
        inside = (run.t > start) & (run.t <= stop)
        return float(np.ptp(run.q[inside, 0]))

    paper, code, _ = run_plant_perturbed(case_a, SOFT_PLANT, duration=8.0)
    assert code == 0
    assert paper.metadata['plant']['beam.tip_mass'] == pytest.approx(0.726)
    assert summarize(paper)['separations'] > 2
    assert window_ptp(paper, 6.0, 8.0) > 1.3 * window_ptp(paper, 3.0, 5.0)  # growing
    run, code, _ = run_plant_perturbed(tuned, SOFT_PLANT, duration=8.0)
    assert code == 0
    assert summarize(run)['separations'] <= 2
    assert window_ptp(run, 6.0, 8.0) < 0.5 * window_ptp(run, 3.0, 5.0)  # decaying


def test_ideal_target_undamped_separates_when_the_analysis_says():
    # C = 0: x = p (1 - cos w t) + (v/w) sin w t returns to 0 at w t = 2 (pi - atan(v/(w p)))
    mass, stiffness, k_e, v, depth = 0.06, 12.5, 1000.0, 0.05, 0.02
    result = ideal_target_contact(mass, 0.0, stiffness, k_e, v, depth, duration=0.1)
    w = math.sqrt((stiffness + k_e) / mass)
    p = stiffness * depth / (stiffness + k_e)
    expected = 2.0 * (math.pi - math.atan(v / (w * p))) / w
    assert result['first_separation_s'] == pytest.approx(expected, abs=2e-4)
    assert ideal_target_contact(mass, 1.8, stiffness, k_e, v, depth)['separations'] == 0


def test_the_softest_corner_has_the_tip_mass_up_and_the_stiffness_down(case_a, problem_a):
    label, changes = softest_corner(problem_a)
    assert label == 'beam.tip_mass +10%, beam.youngs_modulus -10%'
    assert changes == pytest.approx({'beam.tip_mass': 0.726, 'beam.youngs_modulus': 1.854e11})
    # Nothing varied: the nominal plant (no beam change).
    assert softest_corner(problem_for_scenarios([case_a], vary=()))[1] == {}


def test_a_candidate_is_the_batch_run_of_the_scenario_with_its_poles(case_a):
    tuned, poles = tuned_poles('case_a_tuned.yaml')
    with_poles = confirm_candidate(case_a, poles, 2.0)
    assert with_poles == confirm_candidate(tuned, None, 2.0)  # the file with those poles
    paper = confirm_candidate(case_a, None, 2.0)
    result = run_batch(case_a, duration=2.0)
    assert paper == {'nominal': {'exit_code': result.exit_code, 'reason': result.reason,
                                 **comparison_numbers(result.run, summarize(result.run))}}
    assert paper['nominal']['peak_force_n'] > 0.0  # 2 s: past the contact at 1.6 s
    assert paper['nominal']['max_abs_command'] != with_poles['nominal']['max_abs_command']


def test_a_candidate_the_controller_refuses_is_recorded_with_the_reason(case_a):
    runs = confirm_candidate(case_a, [5.0, 1.0, 3.0, 2.0], 0.3,
                             plant_only={'beam.tip_mass': 0.7})
    assert set(runs) == {'nominal', 'plant_only'}
    for numbers in runs.values():
        assert numbers['exit_code'] == 1 and list(numbers) == ['exit_code', 'reason']
        assert 'free-phase gains refused: sampled free-motion closed loop unstable' in \
            numbers['reason']

"""Tests of experiments.margins: the tuner's problem (gain sets, walls, plant corners) and its
margin evaluator, against independently assembled sampled loops."""

import math

import numpy as np
import pytest

from support.scenario_files import tuned_poles
from flexlink_impedance_controller.design.closed_loop import sampled_closed_loop
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.design.surface import design_surface
from flexlink_impedance_controller.experiments.margins import (
    MarginEvaluator, paper_poles, plant_corners, problem_for_scenarios)
from flexlink_plant.model import BeamParameters, ModalModel, PAPER_BEAM


def test_problem_has_both_gain_sets_the_walls_and_the_corners(problem_a):
    assert [label for label, _ in problem_a.gain_sets] == ['case_a free', 'case_a contact']
    assert problem_a.gain_sets[1][1]['impedance.stiffness'] == 12.5
    assert problem_a.walls == (100.0, 1000.0, 10000.0)
    labels = [label for label, _ in problem_a.corners]
    assert labels[0] == 'nominal' and len(labels) == 5
    assert problem_a.corners[1][1] == pytest.approx({'beam.tip_mass': 0.726,
                                                     'beam.youngs_modulus': 2.266e11})


def test_objective_equals_an_independent_spectral_radius(problem_a, evaluator_a):
    poles = [-2.0, 5.0, -9.0, 3.0]
    evaluation = evaluator_a.evaluate(poles)
    assert len(evaluation.checked) == 2 * 5 * 4
    radii = []
    for label, values in problem_a.gain_sets:
        values = dict(values, **{'vibration.poles': poles})
        design = design_surface(PAPER_BEAM, ControllerSettings.from_values(values))
        for corner, changes in problem_a.corners:
            plant = ModalModel(BeamParameters.from_values(dict(values, **changes)), 4)
            for k_e in (0.0, 100.0, 1000.0, 10000.0):
                Phi = sampled_closed_loop(design, plant, k_e)
                radii.append(float(np.max(np.abs(np.linalg.eigvals(Phi)))))
    got = [entry['spectral_radius'] for entry in evaluation.checked]
    np.testing.assert_allclose(got, radii, rtol=1e-12)
    assert evaluation.margin_per_s == pytest.approx(-math.log(max(radii)) / 1e-3, rel=1e-9)


def test_paper_rule_fails_the_robust_check(problem_a, evaluator_a):
    poles = paper_poles(problem_a)
    assert poles[:2] == pytest.approx([-0.0480555, 4.002312], rel=1e-5)
    evaluation = evaluator_a.evaluate(poles)
    assert evaluation.margin_per_s < 0.0 and not evaluation.feasible


@pytest.mark.parametrize('name', ['case_a_tuned.yaml', 'case_b_tuned.yaml'])
def test_tuned_scenarios_are_robustly_stable(name):
    scenario, poles = tuned_poles(name)
    evaluation = MarginEvaluator(problem_for_scenarios([scenario])).evaluate(poles)
    assert all(entry['spectral_radius'] < 1.0 for entry in evaluation.checked)
    walls = {entry['contact_stiffness'] for entry in evaluation.checked}
    assert walls == {0.0, 100.0, 1000.0, 10000.0}
    assert evaluation.margin_per_s >= 0.1
    assert evaluation.impedance_error_max <= 1.3


def test_plant_corners_refuse_bad_fractions():
    with pytest.raises(ValueError, match=r'fraction in \(0, 1\)'):
        plant_corners({'beam.tip_mass': 0.66}, [('beam.tip_mass', 1.5)])
    with pytest.raises(ValueError, match='expected one of'):
        plant_corners({}, [('wall.stiffness', 0.1)])


def test_plant_corners_without_a_variation_are_the_nominal_plant_once():
    assert plant_corners({'beam.tip_mass': 0.66}, ()) == (('nominal', {}),)
    one = plant_corners({'beam.tip_mass': 0.66}, [('beam.tip_mass', 0.1)])
    assert [label for label, _ in one] == ['nominal', 'beam.tip_mass +10%', 'beam.tip_mass -10%']
    assert one[1][1] == {'beam.tip_mass': pytest.approx(0.726)}

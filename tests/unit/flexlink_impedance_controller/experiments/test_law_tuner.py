"""The sweeps and the tuner for a law other than the sliding-mode law.

``flexlink sweep --simulate`` runs the example law (from the scenario file) over its own
parameter, each point what ``flexlink batch SCENARIO --set ...`` of that point gives; the
stability map maps a law's linear form; ``flexlink tune`` tunes what a law declares
(``tunable``) and refuses, in one line, a law that declares nothing.
"""

import math

import numpy as np
import pytest

from flexlink_examples.hub_impedance import FORCE_FEEDBACK, HubImpedanceDesign
from flexlink_impedance_controller.control.law_interface import check_linear_loop
from flexlink_impedance_controller.experiments.margins import problem_for_scenarios
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_impedance_controller.experiments.law_tuner import LawMarginEvaluator, tune_law
from support.laws import CASE_A, EXAMPLE

OWN = FORCE_FEEDBACK.name
DEFAULTS = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}


def test_tune_finds_the_stable_force_feedback_of_the_example_law(tmp_path):
    scenario = load_scenario(CASE_A)
    sets = [f'controller.law={EXAMPLE}', 'validation.strict=false']
    problem = problem_for_scenarios([scenario], sets=sets)
    result = tune_law(problem, n_starts=2, budget=30)
    best = result.best
    # Independently: the example's check (check_linear_loop of its gain row) on every corner
    # plant, for rho on a grid: the best rho is the grid's best, and stable.
    period = problem.period
    walls = problem.walls
    evaluator = LawMarginEvaluator(problem, result.ranges)

    def worst_radius(rho):
        radii = []
        for _, values in problem.gain_sets:
            design = HubImpedanceDesign(values['impedance.mass'], values['impedance.damping'],
                                        values['impedance.stiffness'], values['beam.length'],
                                        rho)
            for _, plant in evaluator.plants:
                analysis, _ = check_linear_loop(design.linear(plant.n_modes), plant, period,
                                                walls, strict=False)
                radii += analysis.spectral_radii
        return max(radii)

    assert best.spectral_radius == pytest.approx(worst_radius(best.values[OWN]), rel=1e-12)
    assert best.margin_per_s == pytest.approx(-math.log(best.spectral_radius) / period,
                                              rel=1e-12)
    grid = [worst_radius(rho) for rho in np.linspace(0.0, 1.0, 11)]
    assert best.spectral_radius <= min(grid) * (1 + 1e-12)
    assert best.stable and best.margin_per_s > 0.0
    assert result.start.values == {OWN: 1.0} and result.start.spectral_radius > 1.0
    assert len(best.checked) == len(problem.gain_sets) * len(problem.corners) * (1 + len(walls))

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
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS, ControllerSettings
from flexlink_impedance_controller.experiments.stability_map import run_sweep
from flexlink_impedance_controller.experiments.law_stability_map import LawSweepEvaluator
from flexlink_impedance_controller.experiments.law_tuner import LawMarginEvaluator, tune_law
from flexlink_plant.model import BeamParameters
from support.laws import CASE_A, EXAMPLE

OWN = FORCE_FEEDBACK.name
DEFAULTS = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}


def test_the_stability_map_of_a_linear_law_is_its_linear_check():
    values = {**DEFAULTS, 'controller.law': 'collocated_pd', 'validation.strict': False}
    settings = ControllerSettings.from_values(values)
    beam = BeamParameters.from_values(values)
    result = run_sweep(beam, settings, 4, (100.0, 1000.0), axes='kc', points=8,
                       ranges=((5.0, 20.0), (1.0, 3.0)), processes=1, law_values=values)
    assert result.law == 'collocated_pd' and not result.refused
    for i2, damping in enumerate(result.second):
        for i1, stiffness in enumerate(result.first):
            core = ControllerCore({**values, 'impedance.stiffness': float(stiffness),
                                   'impedance.damping': float(damping),
                                   'validation.contact_stiffness': [100.0, 1000.0]})
            free, k100, k1000 = core.analysis.spectral_radii
            assert result.free_radius[i2, i1] == pytest.approx(free, rel=1e-12)
            assert result.radius[0, i2, i1] == pytest.approx(k100, rel=1e-12)
            assert result.radius[1, i2, i1] == pytest.approx(k1000, rel=1e-12)
    # A point the law refuses is recorded with the law's reason (no force feedback, no
    # hub damping: the example's check refuses C = 0).
    evaluator = LawSweepEvaluator({**values, 'controller.law': EXAMPLE, OWN: 1.0}, 4,
                                  (100.0,))
    free, radii, reason = evaluator.spectral_radii(0.06, 0.0, 16.0)
    assert math.isnan(free) and math.isnan(radii[0])
    assert reason.startswith('impedance.damping = 0.0 refused by hub_impedance')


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

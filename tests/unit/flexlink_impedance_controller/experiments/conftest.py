"""Fixtures of the experiments' unit tests: case (a), its tuning problem and its evaluator."""

import pytest

from support.scenario_files import SCENARIO_DIR
from flexlink_impedance_controller.experiments.margins import (
    MarginEvaluator, problem_for_scenarios)
from flexlink_impedance_controller.scenario.schema import load_scenario


@pytest.fixture(scope='module')
def case_a():
    return load_scenario(SCENARIO_DIR / 'case_a.yaml')


@pytest.fixture(scope='module')
def problem_a(case_a):
    return problem_for_scenarios([case_a])


@pytest.fixture(scope='module')
def evaluator_a(problem_a):
    return MarginEvaluator(problem_a)

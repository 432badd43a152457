"""Tests of experiments.simulated_sweep_linear: the linear loop's verdict at a sweep point."""

import pytest

from support.scenario_files import SCENARIO_DIR
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.experiments.simulated_sweep_linear import (
    linear_spectral_radius, point_linear_radius, resolved_linear_radius)
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.scenario.schema import load_scenario

CASE_A = SCENARIO_DIR / 'case_a.yaml'


def test_the_simulated_sweeps_linear_verdict_uses_the_laws_linear_form(tmp_path):
    path = tmp_path / 'collocated.yaml'
    path.write_text(CASE_A.read_text() + 'pinned:\n  controller.law: collocated_pd\n'
                    '  validation.strict: false\n')
    resolved = resolve_run(load_scenario(path), check_design=False)
    contact = {**resolved.controller, **resolved.scenario.contact_gains,
               'validation.contact_stiffness': [resolved.plant['wall.stiffness']]}
    free_radius, wall_radius = ControllerCore(contact).analysis.spectral_radii
    free_core = ControllerCore({**resolved.controller, 'validation.contact_stiffness': []})
    expected = max(free_core.analysis.free_spectral_radius, wall_radius)
    assert linear_spectral_radius(resolved) == pytest.approx(expected, rel=1e-12)
    assert expected > 1.0  # the baseline is unstable against case (a)'s wall


def test_the_sliding_mode_radius_is_the_design_checks_larger_phase():
    # The sweep's evaluator (experiments/stability_map.py: one evaluator per beam, modes, wall
    # and gains but the impedance, kept between points) against the design check of each
    # phase's own values (ControllerCore): the free phase free, the contact phase at the wall.
    for sets in ([], ['impedance.stiffness=20.0'], ['wall.stiffness=1000.0']):
        resolved = resolve_run(load_scenario(CASE_A), sets, check_design=False)
        wall = resolved.plant['wall.stiffness']
        contact = {**resolved.controller, **resolved.scenario.contact_gains,
                   'validation.contact_stiffness': [wall], 'validation.strict': False}
        free = {**resolved.controller, 'validation.contact_stiffness': [],
                'validation.strict': False}
        free_loop = ControllerCore(free).analysis.closed_loop[0]
        wall_loop = ControllerCore(contact).analysis.closed_loop[1]
        assert (free_loop.contact_stiffness, wall_loop.contact_stiffness) == (0.0, wall)
        expected = max(free_loop.sampled_spectral_radius, wall_loop.sampled_spectral_radius)
        assert linear_spectral_radius(resolved) == pytest.approx(expected, rel=1e-9), sets


def test_a_point_has_no_linear_verdict_with_a_wall_damper_or_refused_values():
    scenario = load_scenario(CASE_A)
    resolved = resolve_run(scenario, [], check_design=False, with_text=False)
    assert point_linear_radius(scenario, []) == linear_spectral_radius(resolved)
    assert resolved_linear_radius(resolved) == linear_spectral_radius(resolved)
    assert point_linear_radius(scenario, ['wall.damping=0.5']) is None
    assert point_linear_radius(scenario, ['impedance.mass=-1.0']) is None  # refused value
    assert point_linear_radius(scenario, ['no.such=1']) is None

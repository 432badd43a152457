"""Tests of runs.data: ``RunData`` (a run on the step grid) and its set-up."""

import json
import math

import numpy as np
import pytest
import yaml

from support.synthetic_runs import scenario_document, synthetic_run
from flexlink_impedance_controller.analysis.metrics import summarize
from flexlink_impedance_controller.runs.data import (
    ContactSetup, contact_setup, RunData, run_scenario, run_setup)
from flexlink_impedance_controller.scenario.schema import ScenarioError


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


def test_series_by_name_and_the_modes_one_based():
    run = synthetic_run(n_modes=2)
    np.testing.assert_array_equal(run.series('q_1'), run.q[:, 0])
    np.testing.assert_array_equal(run.series('q_dot_2'), run.q_dot[:, 1])
    assert run.series('force') is run.force
    with pytest.raises(KeyError, match='q_3: run has 2 modes'):
        run.series('q_3')
    with pytest.raises(KeyError, match="unknown quantity 'q_x'"):
        run.series('q_x')


def test_the_scenario_of_a_run_from_a_mapping_yaml_text_or_a_scenario():
    run = synthetic_run()
    document = scenario_document('case_a')
    from_mapping = run_scenario(run)
    assert from_mapping.name == 'case_a' and from_mapping.wall_position_m == 0.16
    run.metadata = {'scenario': yaml.safe_dump(document)}
    assert run_scenario(run) == from_mapping
    run.metadata = {'scenario': from_mapping}
    assert run_scenario(run) is from_mapping
    run.metadata = {}
    assert run_scenario(run) is None
    # A bag's scenario that the schema refuses: the error names where it was read.
    run.metadata = {'scenario': dict(document, duration=-1.0), 'bag': 'runs/x'}
    with pytest.raises(ScenarioError, match=r'^runs/x/metadata.yaml: custom_data scenario_yaml: '
                       'duration: must be > 0'):
        run_scenario(run)


def test_contact_setup_from_the_scenario_and_the_metadata_overrides():
    run = synthetic_run(k_e=1000.0, stiffness=8.0)
    setup = contact_setup(run)
    assert setup == ContactSetup(wall_position_m=0.16, wall_stiffness_n_per_m=1000.0,
                                 contact_stiffness_n_per_m=8.0, contact_mass_kg=0.06,
                                 contact_damping_n_s_per_m=1.8,
                                 desired_position_m=pytest.approx(0.18), name='case_a')
    run.metadata.update({'wall.stiffness': 50, 'contact.desired_position_m': '0.2'})
    changed = contact_setup(run)
    assert changed.wall_stiffness_n_per_m == 50.0 and changed.desired_position_m == 0.2
    assert changed.contact_stiffness_n_per_m == 8.0
    run.metadata = {}
    unknown = contact_setup(run)
    assert unknown.name == '' and math.isnan(unknown.wall_stiffness_n_per_m)
    assert math.isnan(unknown.desired_position_m)


def test_run_setup_gives_the_values_and_poles_each_phase_asks_for():
    setup = run_setup(synthetic_run())
    assert setup.scenario == 'case_a' and setup.duration_s == 5.0
    assert setup.plant['wall.stiffness'] == 100.0 and setup.plant['wall.position'] == 0.16
    assert (setup.free['impedance.damping'], setup.contact['impedance.damping']) == (2.1, 1.8)
    # The first two sliding poles: the roots of M s^2 + C s + K of each phase.
    for poles, (m, c, k) in ((setup.free_poles, (0.06, 2.1, 16.0)),
                             (setup.contact_poles, (0.06, 1.8, 12.5))):
        np.testing.assert_allclose(np.sort_complex(poles[:2]),
                                   np.sort_complex(np.roots([m, c, k])), rtol=1e-12)
    # One pair per design mode after them: the rule -alpha_v zeta_i omega_i +/- j omega_i.
    design_modes = setup.free['design.modes']
    assert len(setup.free_poles) == 2 + 2 * design_modes
    assert setup.free_poles[3] == setup.free_poles[2].conjugate()
    assert setup.free_desired == 'ramp x_d = 0.08 + 0.05 t [m]'
    assert setup.contact_desired == 'constant x_d = 0.18 m (wall + 0.02 m)'
    assert setup.detection == 'f > 0.05 N for 3 consecutive plant steps'
    assert not setup.explicit_poles('free') and not setup.explicit_poles('contact')
    document = json.loads(json.dumps(setup.as_dict()))
    assert document['free_poles'][0] == [setup.free_poles[0].real, setup.free_poles[0].imag]
    assert document['contact'] == setup.contact and document['pinned'] == {}


def test_run_setup_of_a_tuned_run_and_of_a_run_without_a_scenario():
    tuned = run_setup(synthetic_run(name='case_a_tuned'))
    assert tuned.explicit_poles('free') and tuned.explicit_poles('contact')
    # Explicit vibration poles: the pairs the file gives, after the impedance roots.
    assert tuned.free_poles[2:4] == [complex(-2.4233, 6.9636), complex(-2.4233, -6.9636)]
    run = synthetic_run()
    run.metadata = {}
    assert run_setup(run) is None

"""Tests of the design model and the sliding surface (design/surface.py), and the design CLI."""

import argparse
import json
import math

import numpy as np
import pytest

from flexlink_impedance_controller.cli import design as cli_design
from flexlink_impedance_controller.design.closed_loop import realised_impedance
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.surface import design_surface, surface_input_gain
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_plant.model import ModalModel, PAPER_BEAM

CONTACT = {'impedance.damping': 1.8, 'impedance.stiffness': 12.5}


def _relative_pole_error(requested, obtained):
    return np.abs(np.asarray(obtained) - np.asarray(requested)) / np.abs(requested)


def test_rigid_limit_surface_is_the_target_impedance():
    settings = ControllerSettings.from_values({'design.modes': 0})
    design = design_surface(PAPER_BEAM, settings)
    M, C = settings.impedance_mass, settings.impedance_damping
    expected = np.array([1.0, C, M]) / M  # (eta + C e + M e') / M on [eta, e, e']
    scale = design.C[2] / expected[2]
    assert np.allclose(design.C, scale * expected, rtol=1e-12, atol=0.0)
    assert scale == pytest.approx(1.0, rel=1e-12)
    assert design.CB == pytest.approx(PAPER_BEAM.length, rel=1e-12)
    omegas = np.geomspace(1e-3, 1e4, 200)
    realised, target = realised_impedance(design, ModalModel(PAPER_BEAM, 0), omegas)
    assert np.max(np.abs(realised - target) / np.abs(target)) < 1e-9


@pytest.mark.parametrize('values', [
    {},
    CONTACT,
    {'impedance.damping': 2.0 * math.sqrt(0.06 * 16.0)},  # critically damped: double root
    {'design.modes': 4},
    {'vibration.poles': [-3.0, 4.0, -10.0, 50.0]},
])
def test_obtained_sliding_eigenvalues_equal_requested(values):
    settings = ControllerSettings.from_values(values)
    design = design_surface(PAPER_BEAM, settings)
    assert design.sliding_poles.size == 2 * settings.design_modes + 2
    assert np.max(_relative_pole_error(design.requested_poles, design.sliding_poles)) < 1e-6
    # Independent check: eigenvalues of the sliding dynamics A11 - A12 F.
    size = design.C.size
    A_bar = design.T @ design.A @ design.T.T
    reduced = A_bar[:size - 1, :size - 1] - np.outer(A_bar[:size - 1, size - 1], design.F)
    char = np.poly(reduced)
    assert np.allclose(char, np.real(np.poly(design.requested_poles)), rtol=1e-8,
                       atol=1e-8 * np.max(np.abs(char)))


def test_repeated_impedance_pair_is_requested_twice():
    settings = ControllerSettings.from_values({'impedance.damping': 2.0 * math.sqrt(0.06 * 16.0)})
    design = design_surface(PAPER_BEAM, settings)
    double = -settings.impedance_damping / (2.0 * settings.impedance_mass)
    assert design.requested_poles[0] == design.requested_poles[1] == double
    assert np.allclose(design.sliding_poles[:2], double, rtol=1e-6, atol=0.0)


def test_zero_target_stiffness_keeps_the_uncontrollable_integrator():
    settings = ControllerSettings.from_values({'impedance.stiffness': 0.0})
    design = design_surface(PAPER_BEAM, settings)
    assert np.min(np.abs(design.sliding_poles)) < 1e-9
    assert np.max(_relative_pole_error(design.requested_poles[:1], design.sliding_poles[:1])) \
        < 1e-9


def test_cb_near_zero_is_refused_naming_the_value():
    with pytest.raises(DesignError, match=r'C B = 0 is \(near\) zero'):
        surface_input_gain([1.0, 0.0, 2.0], [0.0, 3.0, 0.0])
    assert surface_input_gain([1.0, 2.0], [0.5, 0.0]) == 0.5


def test_paper_cb_is_the_norm_of_b():
    design = design_surface(PAPER_BEAM, ControllerSettings.from_values({}))
    assert design.CB == pytest.approx(np.linalg.norm(design.B), rel=1e-12)
    assert design.CB == pytest.approx(float(design.C @ design.B), rel=1e-12)


def _run_cli(argv, capsys):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    cli_design.register(sub)
    args = parser.parse_args(argv)
    code = args.func(args)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_design_json_keys(capsys):
    code, out, _ = _run_cli(['design', '--json'], capsys)
    assert code == 0
    data = json.loads(out)
    assert {'sliding_surface', 'cb', 'requested_poles', 'sliding_poles', 'closed_loop',
            'impedance_error_max'} <= set(data)
    assert [r['contact_stiffness'] for r in data['closed_loop']] == [0.0, 100.0, 1000.0]


def test_cli_design_options_and_params_file(capsys, tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n    beam:\n      tip_mass: 0.66\n'
                    'impedance_controller:\n  ros__parameters:\n    impedance:\n'
                    '      damping: 1.8\n      stiffness: 12.5\n')
    code, out, _ = _run_cli(['design', '--json', '--params-file', str(path), '--set',
                             'plant.modes=3', '--contact-stiffness', '50'], capsys)
    assert code == 0
    data = json.loads(out)
    assert [r['contact_stiffness'] for r in data['closed_loop']] == [0.0, 50.0]
    assert data['n_plant'] == 3


def test_cli_design_bad_input_exit_2(capsys):
    code, _, err = _run_cli(['design', '--set', 'impedance.mass=-1'], capsys)
    assert code == 2
    assert 'impedance.mass' in err and '[1e-06, 10000]' in err
    code, _, err = _run_cli(['design', '--contact-stiffness', '-5'], capsys)
    assert code == 2 and 'contact-stiffness' in err


@pytest.mark.parametrize('command', ['design', 'sweep'])
def test_a_contact_stiffness_beyond_the_walls_range_is_refused(capsys, tmp_path, command):
    # 1e308 N/m gave a LinAlgError traceback: a wall stiffness takes wall.stiffness's rule.
    from flexlink_impedance_controller.cli.main import main
    code = main([command, '--contact-stiffness', '1e308'] +
                (['--points', '4', '--output', str(tmp_path / 'map')] if command == 'sweep'
                 else []))
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and 'Traceback' not in err
    assert '--contact-stiffness 1e+308 refused' in err and '[0, 1e+07]' in err
    assert not (tmp_path / 'map').exists()


def test_cli_design_unstable_exit_1(capsys):
    code, out, _ = _run_cli(['design', '--set', 'control.period=0.002'], capsys)
    assert code == 1
    assert 'UNSTABLE' in out


def test_design_model_is_the_entry_table_of_the_controller_page():
    # docs/controller.md section 1, entry by entry: the embedding of the model's state space
    # must give exactly these numbers.
    from flexlink_impedance_controller.design.surface import (
        design_model_matrices, design_state_map)

    model = ModalModel(PAPER_BEAM, 2)
    K = 12.5
    A, B, B_f, B_d = design_model_matrices(model, K)
    expected_A = np.zeros((7, 7))
    expected_B, expected_Bf, expected_Bd = np.zeros(7), np.zeros(7), np.zeros(7)
    expected_A[0, 1], expected_Bf[0] = K, 1.0
    expected_A[1, 2] = 1.0
    expected_B[2], expected_Bf[2], expected_Bd[2] = model.k_t, -model.a, -1.0
    for i in range(2):
        w2, c, phi = model.omega[i] ** 2, 2.0 * model.zeta[i] * model.omega[i], model.phi_tip[i]
        expected_A[2, 3 + 2 * i], expected_A[2, 4 + 2 * i] = -phi * w2, -phi * c
        expected_A[3 + 2 * i, 4 + 2 * i] = 1.0
        expected_A[4 + 2 * i, 3 + 2 * i], expected_A[4 + 2 * i, 4 + 2 * i] = -w2, -c
        expected_B[4 + 2 * i], expected_Bf[4 + 2 * i] = -model.b[i], -phi
    np.testing.assert_array_equal(A, expected_A)
    np.testing.assert_array_equal(B, expected_B)
    np.testing.assert_array_equal(B_f, expected_Bf)
    np.testing.assert_array_equal(B_d, expected_Bd)
    # the design state of a 4-mode plant state: tip, its rate and the first two modes
    plant = ModalModel(PAPER_BEAM, 4)
    Pz, ez = design_state_map(2, plant)
    p = np.arange(1.0, 11.0)  # [theta, theta', q_1, q_1', ...]
    z = Pz @ p + ez * 0.5
    assert z[0] == 0.5
    assert z[1] == pytest.approx(PAPER_BEAM.length * p[0] + plant.phi_tip @ p[2::2])
    assert z[2] == pytest.approx(PAPER_BEAM.length * p[1] + plant.phi_tip @ p[3::2])
    np.testing.assert_array_equal(z[3:], p[2:6])
    with pytest.raises(ValueError, match='at least design.modes = 5'):
        design_state_map(5, plant)

"""``flexlink modes``: the modal table and the truncation checks (``docs/plant.md``).

Runs the subcommand in-process through :func:`flexlink_impedance_controller.cli.main.main` and once
as the installed ``flexlink`` executable of the environment running the tests.
"""

import json
import math
from pathlib import Path

from flexlink_impedance_controller.cli.main import main
import pytest

#: The paper's modal values (its table of the first four modes), with the number of decimals
#: they are given to.
PAPER_LAMBDA = (1.10025, 3.98797, 7.10606, 10.23643)
PAPER_OMEGA = ((4.0023, 4), (52.582, 3), (166.95, 2), (346.44, 2))
#: Textbook clamped-free cantilever roots (M_t = 0).
CANTILEVER_LAMBDA = (1.8751, 4.6941, 7.8548, 10.9955)

TOP_KEYS = {'modes', 'k_t', 'sum_phi_tip_sq', 'static_compliance', 'static_compliance_exact'}
MODE_KEYS = {'index', 'lambda', 'omega_rad_s', 'zeta', 'phi_tip', 'b'}

#: Parameters of the paper's beam.
LENGTH, EI, TIP_MASS, DAMPING = 0.9, 2.06e11 * 1.41e-11, 0.66, 1.2e-4


def run_modes(capsys, *args):
    """Run ``flexlink modes ARGS`` in-process; return (exit code, stdout, stderr)."""
    code = main(['modes', *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def modes_json(capsys, *args):
    """Run ``flexlink modes --json ARGS``, check it succeeded and return the parsed output."""
    code, out, err = run_modes(capsys, '--json', *args)
    assert code == 0, err
    assert err == ''
    return json.loads(out)


def assert_decimals(value, expected, decimals):
    """Assert ``value`` rounds to ``expected`` at the given number of decimals."""
    assert abs(value - expected) <= 0.5 * 10.0 ** -decimals, (value, expected)


def test_json_keys_and_paper_values(capsys):
    report = modes_json(capsys)
    assert TOP_KEYS <= set(report)
    assert report['n_modes'] == 4
    assert len(report['modes']) == 4
    for i, mode in enumerate(report['modes']):
        assert MODE_KEYS <= set(mode)
        assert mode['index'] == i + 1
        assert_decimals(mode['lambda'], PAPER_LAMBDA[i], 5)
        assert_decimals(mode['omega_rad_s'], *PAPER_OMEGA[i])
        assert mode['omega_hz'] == pytest.approx(mode['omega_rad_s'] / (2 * math.pi))
        assert mode['zeta'] == pytest.approx(DAMPING * mode['omega_rad_s'] / 2)
        assert mode['b'] > 0.0
    # Tip amplitudes alternate in sign: phi_1(l) > 0, phi_2(l) < 0, ...
    signs = [math.copysign(1.0, mode['phi_tip']) for mode in report['modes']]
    assert signs == [1.0, -1.0, 1.0, -1.0]
    assert report['static_compliance_exact'] == pytest.approx(LENGTH ** 3 / (3 * EI))
    assert report['inverse_tip_mass'] == pytest.approx(1 / TIP_MASS)
    assert report['parameters']['beam.tip_mass'] == TIP_MASS


def test_json_convergence_checks(capsys):
    report = modes_json(capsys)
    rows = report['convergence']
    assert [row['n_modes'] for row in rows] == [1, 2, 3, 4]
    last = rows[-1]
    assert last['k_t'] == report['k_t']
    assert last['sum_phi_tip_sq'] == report['sum_phi_tip_sq']
    assert last['static_compliance'] == report['static_compliance']
    k_t = [row['k_t'] for row in rows]
    # The truncation residual alternates in sign and shrinks towards 0.
    assert all(a * b < 0 for a, b in zip(k_t, k_t[1:]))
    assert all(abs(b) < abs(a) for a, b in zip(k_t, k_t[1:]))
    assert abs(k_t[-1]) < 1e-3
    # sum phi_i(l)^2 grows monotonically towards 1/M_t from below.
    sums = [row['sum_phi_tip_sq'] for row in rows]
    assert all(b > a for a, b in zip(sums, sums[1:]))
    assert sums[-1] < 1 / TIP_MASS
    assert sums[-1] == pytest.approx(1 / TIP_MASS, rel=0.05)
    # The static compliance grows towards l^3 / (3 EI) from below.
    compliance = [row['static_compliance'] for row in rows]
    exact = report['static_compliance_exact']
    assert all(a < b < exact for a, b in zip(compliance, compliance[1:]))
    assert compliance[-1] == pytest.approx(exact, rel=1e-5)


def test_more_modes_converge_further(capsys):
    four = modes_json(capsys)
    ten = modes_json(capsys, '--set', 'plant.modes=10')
    assert ten['n_modes'] == 10 and len(ten['modes']) == 10
    assert abs(ten['k_t']) < abs(four['k_t'])
    assert abs(ten['sum_phi_tip_sq'] - 1 / TIP_MASS) < abs(four['sum_phi_tip_sq'] - 1 / TIP_MASS)
    assert (abs(ten['static_compliance'] - ten['static_compliance_exact'])
            < abs(four['static_compliance'] - four['static_compliance_exact']))


def test_set_plant_modes(capsys):
    report = modes_json(capsys, '--set', 'plant.modes=6')
    assert report['n_modes'] == 6
    assert [mode['index'] for mode in report['modes']] == [1, 2, 3, 4, 5, 6]
    for i, expected in enumerate(PAPER_LAMBDA):
        assert_decimals(report['modes'][i]['lambda'], expected, 5)
    lambdas = [mode['lambda'] for mode in report['modes']]
    assert all(b > a for a, b in zip(lambdas, lambdas[1:]))
    # One root per pi-interval above the first.
    assert [math.floor(lam / math.pi) for lam in lambdas] == [0, 1, 2, 3, 4, 5]


def test_set_zero_tip_mass_gives_cantilever_roots(capsys):
    report = modes_json(capsys, '--set', 'beam.tip_mass=0')
    for mode, expected in zip(report['modes'], CANTILEVER_LAMBDA):
        assert_decimals(mode['lambda'], expected, 4)
    assert report['inverse_tip_mass'] is None
    assert report['parameters']['beam.tip_mass'] == 0.0
    # Without a tip mass every mass-normalised tip amplitude is 2 / sqrt(rho l) in magnitude.
    for mode in report['modes']:
        assert abs(mode['phi_tip']) == pytest.approx(2 / math.sqrt(0.405 * LENGTH), rel=1e-6)


def test_rigid_link(capsys):
    report = modes_json(capsys, '--set', 'plant.modes=0')
    assert report['modes'] == [] and report['convergence'] == []
    assert report['k_t'] == pytest.approx(LENGTH)
    assert report['sum_phi_tip_sq'] == 0.0 and report['static_compliance'] == 0.0


def test_text_output(capsys):
    code, out, err = run_modes(capsys)
    assert code == 0, err
    assert 'lambda' in out and 'omega [rad/s]' in out and 'omega [Hz]' in out
    assert 'convergence' in out and 'l^3/(3EI)' in out and '1/M_t' in out
    for value in ('1.10025', '3.98797', '7.10606', '10.23643'):
        assert value in out


def test_params_file_sections_and_overrides(capsys, tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text(
        '/**:\n'
        '  ros__parameters:\n'
        '    beam:\n'
        '      tip_mass: 0.0\n'
        '    impedance.mass: 0.06   # a controller parameter: ignored in /**\n'
        'flexlink_plant:\n'
        '  ros__parameters:\n'
        '    plant.modes: 3\n'
        '    wall: {stiffness: 1000.0}\n'
        'impedance_controller:\n'
        '  ros__parameters:\n'
        '    plant: {modes: 9}     # the controller section: not read\n')
    report = modes_json(capsys, '--params-file', str(path))
    assert report['n_modes'] == 3
    for mode, expected in zip(report['modes'], CANTILEVER_LAMBDA):
        assert_decimals(mode['lambda'], expected, 4)
    # --set wins over the file.
    report = modes_json(capsys, '--params-file', str(path), '--set', 'plant.modes=2',
                        '--set', 'beam.tip_mass=0.66')
    assert report['n_modes'] == 2
    assert_decimals(report['modes'][0]['lambda'], PAPER_LAMBDA[0], 5)


def test_installed_config_file_gives_paper_values(capsys):
    config = (Path(__file__).resolve().parents[3] / 'ros_ws' / 'src' / 'flexlink_plant'
              / 'config' / 'flexlink.yaml')
    report = modes_json(capsys, '--params-file', str(config))
    assert report['n_modes'] == 4
    for mode, expected in zip(report['modes'], PAPER_LAMBDA):
        assert_decimals(mode['lambda'], expected, 5)


@pytest.mark.parametrize('args, names', [
    (['--set', 'beam.bogus=1'], ['beam.bogus']),
    (['--set', 'beam.length=abc'], ['beam.length']),
    (['--set', 'beam.length=-1'], ['beam.length']),
    (['--set', 'beam.tip_mass=.nan'], ['beam.tip_mass']),
    (['--set', 'plant.modes=11'], ['plant.modes']),
    (['--set', 'plant.modes=2.5'], ['plant.modes']),
    (['--set', 'plant.modes'], ['plant.modes']),
])
def test_bad_set_is_refused(capsys, args, names):
    code, out, err = run_modes(capsys, '--json', *args)
    assert code == 2
    assert out == ''
    assert err.count('\n') == 1 and err.startswith('modes: ')
    for name in names:
        assert name in err


@pytest.mark.parametrize('text, names', [
    ('flexlink_plant:\n  ros__parameters:\n    beam: {bogus: 1.0}\n', ['beam.bogus']),
    ('flexlink_plant:\n  ros__parameters:\n    plant: {modes: four}\n', ['plant.modes']),
    ('/**:\n  ros__parameters:\n    beam.length: 0\n', ['beam.length', 'in [0.001']),
    ('flexlink_plant:\n  modes: 3\n', ['flexlink_plant', 'ros__parameters']),
    ('[1, 2]\n', ['mapping']),
    ('flexlink_plant: {ros__parameters: {plant: [}\n', ['not valid YAML']),
])
def test_bad_params_file_is_refused(capsys, tmp_path, text, names):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    code, out, err = run_modes(capsys, '--params-file', str(path))
    assert code == 2
    assert out == ''
    assert err.count('\n') == 1 and err.startswith('modes: ')
    assert str(path) in err
    for name in names:
        assert name in err


def test_missing_params_file_is_refused(capsys, tmp_path):
    path = tmp_path / 'missing.yaml'
    code, out, err = run_modes(capsys, '--params-file', str(path))
    assert code == 2
    assert err.count('\n') == 1 and str(path) in err

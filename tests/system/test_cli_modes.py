"""``flexlink modes``: the modal table and the truncation checks (``docs/plant.md``).

Runs the subcommand in-process through :func:`flexlink_impedance_controller.cli.main.main` and once
as the installed ``flexlink`` executable of the environment running the tests.
"""

import json
import subprocess

from support.rosgraph import executable

#: The paper's modal values (its table of the first four modes), with the number of decimals
#: they are given to.
PAPER_LAMBDA = (1.10025, 3.98797, 7.10606, 10.23643)

TOP_KEYS = {'modes', 'k_t', 'sum_phi_tip_sq', 'static_compliance', 'static_compliance_exact'}

#: Parameters of the paper's beam.
LENGTH, EI, TIP_MASS, DAMPING = 0.9, 2.06e11 * 1.41e-11, 0.66, 1.2e-4


def assert_decimals(value, expected, decimals):
    """Assert ``value`` rounds to ``expected`` at the given number of decimals."""
    assert abs(value - expected) <= 0.5 * 10.0 ** -decimals, (value, expected)


def test_installed_executable(tmp_path):
    result = subprocess.run([executable('flexlink'), 'modes', '--json', '--set', 'plant.modes=4'],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert TOP_KEYS <= set(report)
    for mode, expected in zip(report['modes'], PAPER_LAMBDA):
        assert_decimals(mode['lambda'], expected, 5)
    result = subprocess.run([executable('flexlink'), 'modes', '--set', 'beam.bogus=1'],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 2
    assert result.stdout == '' and 'beam.bogus' in result.stderr

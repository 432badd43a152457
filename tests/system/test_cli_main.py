"""The ``flexlink`` entry (``cli/main.py``): its parser is built without the numerical modules.

Each subcommand module's ``register`` needs only argparse and the light modules that declare
the choices and defaults it shows (``experiments/defaults.py``, ``analysis/views.py``,
``runs/units.py``, ``runs/engines.py``, ``foxglove/defaults.py``); each command imports what
it runs. Checked in fresh interpreters (what a module loads is process-wide).
"""

import pytest

from support.imports import heavy_modules_loaded, HEAVY_MODULES


def test_building_the_parser_loads_no_numerical_module():
    # Every subcommand's register() runs (options, choices, defaults, help texts), yet SciPy
    # (stats, optimize, linalg), numba, matplotlib, NumPy, the bag readers and the plant model
    # are left to the command that runs them.
    loaded = heavy_modules_loaded(
        'import sys\n'
        'from flexlink_impedance_controller.cli.main import build_parser, SUBCOMMAND_MODULES\n'
        'parser = build_parser()\n'
        'assert len(parser._subparsers._group_actions[0].choices) == 11\n'
        'assert all(name in sys.modules for name in SUBCOMMAND_MODULES)')
    assert loaded == []


@pytest.mark.parametrize('module', [
    'flexlink_impedance_controller.experiments.defaults',
    'flexlink_impedance_controller.analysis.views',
    'flexlink_impedance_controller.runs.units',
    'flexlink_impedance_controller.runs.engines',
    'flexlink_msgs_py.foxglove.defaults',
])
def test_the_parsers_light_modules_stay_light(module):
    assert heavy_modules_loaded(f'import {module}') == []


def test_the_probe_sees_a_numerical_module():
    # Not vacuous: a module that steps the plant is seen with NumPy, SciPy and the model.
    loaded = heavy_modules_loaded('import flexlink_plant.plant')
    assert {'numpy', 'scipy', 'scipy.linalg', 'flexlink_plant.model'} <= set(loaded)
    assert set(loaded) <= set(HEAVY_MODULES)


def test_a_command_loads_what_it_runs():
    # The imports moved into the commands: `flexlink modes` still computes its table.
    loaded = heavy_modules_loaded(
        'import contextlib, io, json\n'
        'from flexlink_impedance_controller.cli.main import main\n'
        'out = io.StringIO()\n'
        'with contextlib.redirect_stdout(out):\n'
        '    assert main(["modes", "--json"]) == 0\n'
        'assert json.loads(out.getvalue())["n_modes"] == 4')
    assert 'flexlink_plant.model' in loaded and 'numpy' in loaded


def test_blas_loaded_after_the_limit_runs_one_thread():
    # flexlink limits BLAS before its command imports NumPy and SciPy: the limit must hold for
    # libraries loaded later too (threadpoolctl alone limits only the loaded ones; this fails
    # with it alone on a machine of two or more cores).
    code = ('import os\n'
            'os.environ.pop("OPENBLAS_NUM_THREADS", None)\n'
            'from flexlink_msgs_py.blas import one_blas_thread\n'
            'one_blas_thread()\n'
            'import numpy, scipy.linalg\n'
            'from threadpoolctl import threadpool_info\n'
            'threads = {e["num_threads"] for e in threadpool_info() if e["user_api"] == "blas"}\n'
            'assert len(threadpool_info()) >= 2 and threads == {1}, threadpool_info()')
    assert 'numpy' in heavy_modules_loaded(code)

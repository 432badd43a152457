"""Which modules a piece of code loads, run in a fresh interpreter of this environment."""

import json
from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parents[2]

#: The numerical and reader libraries the ``flexlink`` parser does without (each costs tens to
#: hundreds of milliseconds at start-up): what the light modules must not load.
HEAVY_MODULES = ('numpy', 'scipy', 'scipy.linalg', 'scipy.optimize', 'scipy.stats', 'numba',
                 'matplotlib', 'rosbags', 'flexlink_plant.model')


def heavy_modules_loaded(code, heavy=HEAVY_MODULES):
    """The modules of ``heavy`` that are in ``sys.modules`` after ``code`` ran.

    ``code`` runs in a new process of this Python (``sys.executable``), so nothing imported by
    the tests themselves counts.
    """
    probe = (f'{code}\nimport json, sys\n'
             f'print(json.dumps([name for name in {tuple(heavy)!r} if name in sys.modules]))\n')
    result = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                            cwd=REPO, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])

"""docs/your-own-gains.md: every shell block runs, in order, as written (from a folder that has
the repository's scenarios/, with the virtualenv's commands on PATH)."""

import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / 'docs' / 'your-own-gains.md'


def shell_blocks():
    return re.findall(r'```sh\n(.*?)```', DOC.read_text(), re.S)


def test_the_doc_has_its_steps():
    blocks = shell_blocks()
    assert len(blocks) == 7
    text = '\n'.join(blocks)
    for command in ('flexlink design', 'flexlink batch', 'flexlink run', 'flexlink plot',
                    'set_parameters', 'run_from_bag'):
        assert command in text, command


@pytest.mark.slow
def test_every_command_of_the_doc_runs(tmp_path):
    pytest.importorskip('rclpy')
    (tmp_path / 'scenarios').symlink_to(REPO / 'scenarios')
    script = 'set -e\n' + '\n'.join(shell_blocks())
    env = dict(os.environ, PATH=f'{Path(sys.executable).parent}{os.pathsep}'
               f'{os.environ.get("PATH", "")}', MPLBACKEND='Agg')
    result = subprocess.run(['bash', '-c', script], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    runs = tmp_path / 'runs'
    assert 'impedance.stiffness: 20.0' in (runs / 'my_case.yaml').read_text()
    assert list(runs.glob('compare/*_overlay/overlay_contact_force.png'))
    assert (runs / 'my_run' / 'plot_tip_force_q1_u.png').is_file()
    assert 'SetParametersResult(successful=True' in result.stdout
    assert (runs / 'my_run' / 'force.png').is_file()
    # the steady force of eqs. 69-71 with K = 20 N/m: K k_e d / (K + k_e) = 0.3333 N
    final_force = float(result.stdout.strip().splitlines()[-1].split()[1])
    assert abs(final_force - 20.0 * 100.0 * 0.02 / 120.0) < 1e-3

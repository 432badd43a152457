"""``flexlink plot``: a bag, a run folder or a batch run's table to a PNG, without a display."""

import os
from pathlib import Path
import subprocess

import pytest
from support.rosgraph import executable

from flexlink_impedance_controller.cli.plot import parse_series

REPO = Path(__file__).resolve().parents[2]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'


def _no_display():
    env = dict(os.environ, MPLBACKEND='Agg')
    env.pop('DISPLAY', None)
    env.pop('WAYLAND_DISPLAY', None)
    return env


def test_unknown_series_is_one_line_naming_it_and_the_allowed_ones(tmp_path):
    result = subprocess.run([executable('flexlink'), 'plot', str(tmp_path), '--series',
                             'tip,bogus,q1'], capture_output=True, text=True, env=_no_display())
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert "'bogus'" in lines[0] and 'allowed: tip, force, u' in lines[0] and 'q1' in lines[0]
    assert not list(tmp_path.iterdir())
    assert parse_series('tip, force') == ('tip', 'force')


def test_plot_of_a_bag_writes_a_png_beside_it_and_says_where(tmp_path):
    pytest.importorskip('rclpy')
    from support.bags import record_bag
    bag = record_bag(tmp_path / 'by_hand', 30, skip=(10, 11),
                     scenario=CASE_A.read_text())
    result = subprocess.run([executable('flexlink'), 'plot', str(bag), '--series',
                             'tip,force,q1,u'], capture_output=True, text=True,
                            env=_no_display(), timeout=120)
    assert result.returncode == 0, result.stderr
    png = tmp_path / 'by_hand_analysis' / 'plot_tip_force_q1_u.png'
    assert f'wrote {png}' in result.stdout
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'

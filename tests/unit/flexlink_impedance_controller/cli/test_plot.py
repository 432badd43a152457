"""``flexlink plot``: a bag, a run folder or a batch run's table to a PNG, without a display."""

from pathlib import Path

import numpy as np
import pytest

from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.cli.plot import read_run_csv

REPO = Path(__file__).resolve().parents[4]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'


def test_plot_of_a_run_folder_and_a_mode_it_lacks(tmp_path, capsys, monkeypatch):
    pytest.importorskip('rclpy')
    from support.bags import record_bag
    from flexlink_impedance_controller.cli import plot as cli_plot
    monkeypatch.setattr(cli_plot, '_interactive_backend', lambda: False)
    run = tmp_path / 'run'
    record_bag(run / 'bag', 12, scenario=CASE_A.read_text())
    assert main(['plot', str(run), '--series', 'q2,theta', '--output',
                 str(tmp_path / 'x.png')]) == 0
    assert (tmp_path / 'x.png').is_file()
    # The test bag has two modes.
    assert main(['plot', str(run), '--series', 'q3']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'q_3' in err[0] and '2 modes' in err[0]


def test_plot_of_a_batch_run_folder_reads_its_table(tmp_path, capsys, monkeypatch):
    from flexlink_impedance_controller.cli import plot as cli_plot
    monkeypatch.setattr(cli_plot, '_interactive_backend', lambda: False)
    folder = tmp_path / 'b'
    assert main(['batch', str(CASE_A), '--duration', '0.3', '--csv', '--output',
                 str(folder)]) == 0
    run = read_run_csv(folder / 'run.csv')
    assert run.t.size == 301 and run.n_modes == 4
    assert np.isfinite(run.force).all()
    capsys.readouterr()
    assert main(['plot', str(folder)]) == 0
    assert f'wrote {folder / "plot_tip_force_q1_u.png"}' in capsys.readouterr().out
    assert main(['plot', str(tmp_path)]) == 2
    assert 'not a bag or a run folder' in capsys.readouterr().err

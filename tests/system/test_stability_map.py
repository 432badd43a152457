"""Tests of the stability map (``flexlink sweep``)."""

import csv

import numpy as np
import pytest

from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.experiments.stability_map import run_sweep
from flexlink_plant.model import PAPER_BEAM

SETTINGS = ControllerSettings.defaults(impedance_damping=1.8, impedance_stiffness=12.5)


def test_pool_and_single_process_give_the_same_map():
    kwargs = dict(stiffnesses=(0.0, 1000.0), axes='kc', points=2 * 36,
                  ranges=((1.0, 40.0), (0.5, 6.0)), chunk_size=5)
    single = run_sweep(PAPER_BEAM, SETTINGS, 4, processes=1, **kwargs)
    pooled = run_sweep(PAPER_BEAM, SETTINGS, 4, processes=2, **kwargs)
    np.testing.assert_array_equal(single.radius, pooled.radius)
    assert single.radius.shape == (2, 6, 6)
    assert single.stable.any() and not single.stable.all()


def test_cli_writes_csv_and_png(tmp_path, capsys):
    code = main(['sweep', '--points', '50', '--contact-stiffness', '0',
                 '--contact-stiffness', '1000', '--range', '-40', '-2', '--processes', '1',
                 '--output', str(tmp_path)])
    assert code == 0
    captured = capsys.readouterr()
    assert '100.0 %' in captured.err
    assert 'k_e = 1000 N/m' in captured.out
    with open(tmp_path / 'stability_map.csv') as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 2 * 5 * 5
    assert {row['k_e'] for row in rows} == {'0', '1000'}
    for row in rows:
        M, C, K = float(row['M']), float(row['C']), float(row['K'])
        p1, p2 = float(row['p1']), float(row['p2'])
        assert C == pytest.approx(-M * (p1 + p2)) and K == pytest.approx(M * p1 * p2)
        assert row['stable'] == str(int(float(row['spectral_radius']) < 1.0))
    assert (tmp_path / 'stability_map.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'

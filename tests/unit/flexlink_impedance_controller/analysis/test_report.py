"""Tests of the run report (report.md, figures, CSV) on synthetic data with known answers."""

import json

import numpy as np
import pytest

from support.synthetic_runs import synthetic_run
from flexlink_impedance_controller.runs.data import run_columns
from flexlink_impedance_controller.analysis.metrics import summarize
from flexlink_impedance_controller.analysis.claims import claims
from flexlink_impedance_controller.analysis.report import write_report, write_csv
from flexlink_impedance_controller.analysis.figures import write_overlay, FIGURE_QUANTITIES
from flexlink_impedance_controller.runs.folder import write_summary


def test_write_report(tmp_path):
    run = synthetic_run()
    summary = summarize(run)
    claim_list = claims(run, summary)
    paths = write_report(tmp_path / 'run', run, summary, claim_list)
    for stem in ('theta', 'theta_dot', 'q_1', 'q_2', 'tip_position', 'contact_force',
                 'overview'):
        path = tmp_path / 'run' / f'{stem}.png'
        assert path.exists() and path.stat().st_size > 1000
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    report = (tmp_path / 'run' / 'report.md').read_text()
    assert report.splitlines()[2] == '## Set-up'  # the report starts with the set-up
    assert '| claim | measured | verdict |' in report
    assert '- **stable** (contact phase: no envelope grows' in report
    for claim in claim_list:
        assert claim['claim'] in report
    assert '**holds**' in report and '**not tested by this run**' in report
    assert 'Incomplete data' not in report
    assert not (tmp_path / 'run' / 'summary.json').exists()  # one writer: write_summary
    document = write_summary(tmp_path / 'run', dict(summary, nothing=float('nan')),
                             claim_list, 0, 'done', 'batch', 1.5)
    stored = json.loads((tmp_path / 'run' / 'summary.json').read_text())
    assert stored == document
    assert stored['separations'] == summary['separations'] and stored['nothing'] is None
    assert len(stored['claims']) == len(claim_list) and stored['exit_code'] == 0
    assert paths['report'].name == 'report.md'


def test_report_names_the_missing_data(tmp_path):
    # A bag salvaged by flexlink bag repair: its missing time ranges head the report.
    run = synthetic_run()
    run.metadata['gaps'] = [(1.25, 1.5)]
    summary = summarize(run)
    assert summary['data_gaps_s'] == [[1.25, 1.5]]
    write_report(tmp_path, run, summary, claims(run, summary))
    report = (tmp_path / 'report.md').read_text().splitlines()
    verdicts = report.index('## Verdicts')
    assert report[verdicts - 2] == ('**Incomplete data: the verdicts below are on a bag with '
                                    'plant steps missing (1.250 to 1.500 s).**')


def test_single_mode_run_skips_q2(tmp_path):
    run = synthetic_run(n_modes=1)
    paths = write_report(tmp_path, run, summarize(run), claims(run, summarize(run)))
    assert 'q_2' not in paths
    assert (tmp_path / 'overview.png').stat().st_size > 1000


def test_write_overlay(tmp_path):
    runs = {'K = 8': synthetic_run(stiffness=8.0, name='case_c_k8'),
            'K = 15': synthetic_run(stiffness=15.0, name='case_c_k15')}
    paths = write_overlay(tmp_path, runs)
    assert len(paths) == len(FIGURE_QUANTITIES) + 1
    for path in paths.values():
        assert path.name.startswith('overlay_') and path.stat().st_size > 1000
    with pytest.raises(ValueError):
        write_overlay(tmp_path, {})


def test_write_csv_full_precision_with_units(tmp_path):
    run = synthetic_run()
    paths = write_csv(tmp_path, {'run': run_columns(run), 'small': {'a': [1, 2], 'b': [3, 4]},
                                 'stamps': {'log_time [ns]': np.array([1734567890123456789,
                                                                       1734567890123456790])}})
    lines = paths['run'].read_text().splitlines()
    header = lines[0].split(',')
    assert header[:4] == ['t [s]', 'theta [rad]', 'theta_dot [rad/s]', 'tau [N m]']
    assert 'x [m]' in header and 'force [N]' in header and 'u [rad/s^2]' in header
    assert 'q_1 [m kg^0.5]' in header and 'q_dot_2 [m kg^0.5/s]' in header
    # Times with 9 decimals (the ns grid), every other value reading back to the same double.
    assert lines[1723].split(',')[0] == '1.722000000'
    data = np.loadtxt(paths['run'], delimiter=',', skiprows=1)
    np.testing.assert_array_equal(data[:, header.index('x [m]')], run.x)
    np.testing.assert_array_equal(data[:, header.index('q_1 [m kg^0.5]')], run.q[:, 0])
    np.testing.assert_array_equal(data[:, 0], np.round(run.t, 9))
    assert paths['small'].read_text() == 'a,b\n1,3\n2,4\n'
    assert paths['stamps'].read_text().splitlines()[1:] == ['1734567890123456789',
                                                            '1734567890123456790']
    with pytest.raises(ValueError, match='different lengths'):
        write_csv(tmp_path, {'bad': {'a': [1, 2], 'b': [1]}})

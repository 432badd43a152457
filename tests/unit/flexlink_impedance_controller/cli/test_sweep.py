"""The four experiments and the command-line jobs around them (batch, analyze, overlay)."""

import json
from pathlib import Path

import pytest

from flexlink_impedance_controller.cli.main import main

REPO = Path(__file__).resolve().parents[4]
SCENARIOS = sorted((REPO / 'scenarios').glob('*.yaml'))


def test_all_four_experiments_exist():
    # the paper's four, and cases (a) and (b) with tuned vibration poles
    assert [path.stem for path in SCENARIOS] == ['case_a', 'case_a_tuned', 'case_b',
                                                 'case_b_tuned', 'case_c_k15', 'case_c_k8']


@pytest.mark.parametrize('scenario', SCENARIOS, ids=lambda path: path.stem)
def test_every_experiment_runs_through_contact(scenario, tmp_path, capsys):
    code = main(['batch', str(scenario), '--duration', '2.5', '--json', '--output',
                 str(tmp_path / 'out')])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    # 0.6 to 0.9 s of contact: too short to judge the envelope; case (b) (both designs) is
    # still bouncing off the wall at 2.5 s.
    bouncing = scenario.stem.startswith('case_b')
    assert summary['exit_code'] == 0
    assert summary['stability'] == ('limit cycle' if bouncing else 'not resolved')
    assert summary['stable'] is (False if bouncing else None)
    assert summary['setup']['scenario'] == scenario.stem
    assert 1.5 < summary['contact_time_s'] < 1.9
    assert summary['steps'] == 2501
    assert (tmp_path / 'out' / 'summary.json').is_file()
    claims = {claim['claim']: claim['verdict'] for claim in summary['claims']}
    assert set(claims.values()) <= {'holds', 'does not hold', 'not reproduced',
                                    'not tested by this run'}


def test_case_c_overlay_and_figures(tmp_path, capsys):
    pair = [str(REPO / 'scenarios' / name) for name in ('case_c_k8.yaml', 'case_c_k15.yaml')]
    code = main(['batch', *pair, '--duration', '2.5', '--figures', '--output', str(tmp_path)])
    assert code == 0
    overlays = sorted(tmp_path.glob('*_overlay/overlay_*.png'))
    assert {path.stem for path in overlays} >= {'overlay_theta', 'overlay_tip_position',
                                                'overlay_contact_force', 'overlay_q_1'}
    assert all(path.stat().st_size > 10_000 for path in overlays)
    for run in tmp_path.glob('*_batch'):
        for name in ('theta', 'theta_dot', 'q_1', 'q_2', 'tip_position', 'contact_force',
                     'overview'):
            assert (run / f'{name}.png').stat().st_size > 0


def test_batch_set_override_changes_the_run(tmp_path, capsys):
    case_a = str(REPO / 'scenarios' / 'case_a.yaml')
    main(['batch', case_a, '--duration', '2.5', '--json', '--output', str(tmp_path / 'a')])
    default = json.loads(capsys.readouterr().out)
    main(['batch', case_a, '--duration', '2.5', '--json', '--output', str(tmp_path / 'b'),
          '--set', 'wall.position=0.14'])
    moved = json.loads(capsys.readouterr().out)
    assert moved['wall_position_m'] == 0.14
    assert moved['contact_time_s'] < default['contact_time_s']


@pytest.mark.parametrize('arguments, text', [
    (['--set', 'no.such=1'], 'no.such'),
    (['--set', 'wall.stiffness=-3.0'], 'wall.stiffness'),
    (['--duration', '-1'], 'duration'),
])
def test_batch_refuses_bad_arguments(arguments, text, tmp_path, capsys):
    code = main(['batch', str(REPO / 'scenarios' / 'case_a.yaml'), '--output',
                 str(tmp_path / 'never'), *arguments])
    assert code == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / 'never').exists()


def test_analyze_takes_a_run_folder_for_its_bag(tmp_path, capsys):
    # "not a bag; try flexlink bag repair" for runs/<run>, the folder flexlink run prints.
    pytest.importorskip('rclpy')
    from support.bags import record_bag
    run = tmp_path / 'run'
    record_bag(run / 'bag', 12,
               scenario=(REPO / 'scenarios' / 'case_a.yaml').read_text())
    assert main(['analyze', str(run), '--no-figures', '--json']) in (0, 1)
    summary = json.loads(capsys.readouterr().out)
    assert summary['steps'] == 12 and (run / 'summary.json').is_file()


def test_analysis_folder_is_the_run_folder_or_one_beside_the_bag(tmp_path):
    from flexlink_impedance_controller.cli.run import analysis_folder
    assert analysis_folder(tmp_path / 'runs' / 'r1' / 'bag') == tmp_path / 'runs' / 'r1'
    assert analysis_folder(tmp_path / 'runs' / 'by_hand') == tmp_path / 'runs' / 'by_hand_analysis'


def test_analyze_of_a_bag_by_hand_writes_into_its_own_folder(tmp_path, capsys):
    # A bag recorded by hand (runs/by_hand): its 20 files went loose into runs/, and the next
    # analysis overwrote them.
    pytest.importorskip('rclpy')
    from support.bags import record_bag
    runs = tmp_path / 'runs'
    for name in ('by_hand', 'by_hand2'):
        record_bag(runs / name, 12,
                   scenario=(REPO / 'scenarios' / 'case_a.yaml').read_text())
    assert main(['analyze', str(runs / 'by_hand'), '--no-figures']) in (0, 1)
    out = capsys.readouterr().out
    assert f'folder:  {runs / "by_hand_analysis"}' in out
    assert (runs / 'by_hand_analysis' / 'summary.json').is_file()
    names = sorted(path.name for path in runs.iterdir())
    assert names == ['by_hand', 'by_hand2', 'by_hand_analysis']
    assert main(['analyze', str(runs / 'by_hand2'), '--no-figures', '--json']) in (0, 1)
    captured = capsys.readouterr()
    assert f'analysis in {runs / "by_hand2_analysis"}' in captured.err
    assert json.loads(captured.out)['steps'] == 12
    assert (runs / 'by_hand2_analysis' / 'summary.json').is_file()


def test_analyze_of_a_long_bag_shows_its_reading_progress(tmp_path, capsys, monkeypatch):
    pytest.importorskip('rclpy')
    from support.bags import record_bag
    from flexlink_impedance_controller.cli import run as cli_run
    from flexlink_msgs_py.bag import io as bag
    # A long bag in miniature: progress every 50 messages, shown from the start.
    monkeypatch.setattr(bag, 'PROGRESS_MESSAGES', 50)
    monkeypatch.setattr(cli_run._ReadingProgress, 'QUIET_S', 0.0)
    path = record_bag(tmp_path / 'long', 40,
                      scenario=(REPO / 'scenarios' / 'case_a.yaml').read_text())
    assert main(['analyze', str(path), '--no-figures']) in (0, 1)
    err = capsys.readouterr().err.splitlines()
    reading = [line for line in err if line.startswith('  analyze: reading')]
    assert reading[0].endswith('left') and ': 50 of 281 messages' in reading[0]
    assert ': 281 of 281 messages, 0 s left' in reading[-1]
    assert any(line.startswith(f'analyze: {path} read in') for line in err)

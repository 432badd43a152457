"""Tests of ``flexlink tune``, its core and the design limits it reports (no rclpy)."""

import argparse
import json
from pathlib import Path

import pytest

from support.scenario_files import tuned_poles
from flexlink_impedance_controller.cli import design as cli_design
from flexlink_impedance_controller.cli import tune as cli_tune
from flexlink_impedance_controller.analysis.metrics import comparison_numbers, summarize
from flexlink_impedance_controller.analysis.report import tuned_comparison
from flexlink_impedance_controller.runs.reference_engine import run_batch
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS, ControllerSettings
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.experiments.tuner import write_params_file
from flexlink_msgs_py.params import load_params_file

SCENARIOS = Path(__file__).resolve().parents[4] / 'scenarios'


def test_tuned_case_a_short_run_does_not_bounce():
    scenario, _ = tuned_poles('case_a_tuned.yaml')
    summary = summarize(run_batch(scenario, duration=4.0).run)
    assert summary['contact_time_s'] is not None
    assert summary['separations'] == 0
    assert summary['max_abs_command'] <= 250.0


def test_output_file_is_a_controller_parameter_file(problem_a, evaluator_a, tmp_path):
    evaluation = evaluator_a.evaluate([-2.4233, 6.9636, -10.067, 3.3763])
    path = tmp_path / 'tuned.yaml'
    write_params_file(path, problem_a, evaluation)
    values = load_params_file(path, ['impedance_controller'], CONTROLLER_NODE_SPECS)
    assert values['vibration.poles'] == pytest.approx([-2.4233, 6.9636, -10.067, 3.3763])
    assert values['impedance.stiffness'] == 16.0 and values['control.period'] == 0.001
    ControllerSettings.from_values(values)


def _cli(module, argv, capsys):
    parser = argparse.ArgumentParser()
    module.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    code = args.func(args)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_tune_json_keys_and_output(capsys, tmp_path):
    output = tmp_path / 'tuned.yaml'
    code, out, err = _cli(cli_tune, [
        'tune', str(SCENARIOS / 'case_a.yaml'), '--starts', '1', '--budget', '10',
        '--workers', '1', '--duration', '0.5', '--max-impedance-error', '50',
        '--vary', 'EI=0.05', '--json', '--output', str(output)], capsys)
    data = json.loads(out)
    assert {'vibration_poles', 'margin_per_s', 'impedance_error_median',
            'impedance_error_max', 'checked', 'front', 'paper', 'confirmation'} <= set(data)
    assert len(data['vibration_poles']) == 4
    assert len(data['checked']) == 2 * 3 * 4  # gain sets x (nominal + 2 corners) x loops
    assert {'gains', 'corner', 'contact_stiffness', 'spectral_radius'} <= set(data['checked'][0])
    assert data['confirmation'][0]['design'] == 'paper rule'
    best = [c for c in data['confirmation'] if c['vibration_poles'] == data['vibration_poles']]
    assert len(best) == 1 and best[0]['design'].endswith('best')
    assert 'separations' in best[0]['runs']['case_a']['nominal']
    assert data['search_time_s'] + data['confirmation_time_s'] <= data['wall_time_s'] + 1e-6
    assert code == (0 if data['margin_per_s'] > 0 else 1)
    assert 'tune: search 1/' in err
    if code == 1:  # no design within the bound: no file a controller would refuse
        assert not output.exists() and 'no parameter file written' in err
        return
    values = load_params_file(output, ['impedance_controller'], CONTROLLER_NODE_SPECS)
    assert values['vibration.poles'] == pytest.approx(data['vibration_poles'])


def test_cli_tune_bad_input(capsys):
    code, _, err = _cli(cli_tune, ['tune', str(SCENARIOS / 'case_a.yaml'), '--vary',
                                   'tip_mass=2'], capsys)
    assert code == 2 and 'beam.tip_mass' in err and '(0, 1)' in err
    code, _, err = _cli(cli_tune, ['tune', str(SCENARIOS / 'missing.yaml')], capsys)
    assert code == 2


def test_cli_design_plant_set_and_limits(capsys):
    code, out, _ = _cli(cli_design, ['design', '--json', '--plant-set', 'beam.tip_mass=0.726',
                                     '--plant-set', 'beam.youngs_modulus=1.854e11'], capsys)
    data = json.loads(out)
    assert code == 1 and not data['closed_loop'][0]['stable']  # paper rule, free motion
    assert data['plant_changes'] == {'beam.tip_mass': 0.726, 'beam.youngs_modulus': 1.854e11}
    assert len(data['non_minimum_phase_zeros']) == 2
    assert [m['contact_stiffness'] for m in data['contact_modes']] == [100.0, 1000.0]
    code, out, _ = _cli(cli_design, ['design', '--set',
                                     'vibration.poles=[-2.4233, 6.9636, -10.067, 3.3763]',
                                     '--plant-set', 'beam.tip_mass=0.726', '--plant-set',
                                     'beam.youngs_modulus=1.854e11'], capsys)
    assert code == 0
    assert 'plant only' in out and 'effective tip mass' in out and 'non-minimum-phase' in out
    code, _, err = _cli(cli_design, ['design', '--plant-set', 'impedance.mass=1'], capsys)
    assert code == 2 and '--plant-set' in err


def test_report_compares_paper_rule_and_tuned():
    scenario, _ = tuned_poles('case_a_tuned.yaml')
    run = run_batch(scenario, duration=3.0).run
    summary = summarize(run)
    comparison = tuned_comparison(run, summary)
    # The numbers of the tuner's confirming runs (summary.json gained 'settled' with them).
    assert comparison['tuned'] == comparison_numbers(run, summary)
    assert set(comparison['paper_rule']) == set(comparison['tuned'])
    assert comparison['tuned']['settled'] is summary['settled']
    assert comparison['tuned']['separations'] == 0
    assert comparison['paper_rule']['max_abs_command'] > 1000.0
    assert comparison['tuned']['max_abs_command'] < 250.0
    assert tuned_comparison(run_batch(load_scenario(SCENARIOS / 'case_a.yaml'),
                                      duration=0.2).run,
                            {}) is None


CASE_A = str(SCENARIOS / 'case_a.yaml')
QUICK = ['--starts', '1', '--budget', '10', '--workers', '1']


@pytest.mark.parametrize('arguments, needle', [
    (['--set', 'design.modes=0'], 'design.modes = 0 refused'),
    (['--wall', '1e308'], '--wall 1e+308 refused'),
    (['--duration', '1e300'], '--duration 1e+300'),
    (['--max-command', 'nan'], '--max-command nan refused'),
    (['--max-impedance-error', 'inf'], '--max-impedance-error inf refused'),
    (['--output', 'OUT/nodir/x.yaml'], 'does not exist'),
    (['--output', 'OUT'], 'is a folder'),
    (['--output', 'OUT/kept.yaml'], 'exists; tune never overwrites'),
])
def test_tune_refuses_bad_arguments_before_the_search(capsys, tmp_path, arguments, needle):
    # Each was found out after minutes of search (or not at all, with a traceback or a
    # file lost at the end).
    (tmp_path / 'kept.yaml').write_text('results of an earlier tune\n')
    arguments = [a.replace('OUT', str(tmp_path)) for a in arguments]
    code, out, err = _cli(cli_tune, ['tune', CASE_A, *QUICK, *arguments], capsys)
    assert code == 2 and 'tune: search' not in err and not out, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in err, lines
    assert (tmp_path / 'kept.yaml').read_text() == 'results of an earlier tune\n'


def test_tune_writes_no_file_without_a_design_the_controller_accepts(capsys, tmp_path):
    # No design within an impossible bound: exit 1, and no file the controller would refuse.
    output = tmp_path / 'tuned.yaml'
    code, out, err = _cli(cli_tune, ['tune', CASE_A, *QUICK, '--no-confirm',
                                     '--max-impedance-error', '0.01', '--output', str(output)],
                          capsys)
    assert code == 1 and not output.exists()
    assert 'paper rule' in out  # the results are printed all the same
    assert 'no parameter file written: no design within the bound' in err


def test_tune_output_goes_under_runs_unless_a_folder_is_named(tmp_path):
    from flexlink_impedance_controller.cli.tune import output_path
    assert output_path('tuned.yaml', ['case_a']) == Path('runs') / 'tuned.yaml'
    assert output_path('./tuned.yaml', ['case_a']) == Path('tuned.yaml')
    assert output_path(str(tmp_path / 'x.yaml'), ['case_a']) == tmp_path / 'x.yaml'
    default = output_path('', ['case_a', 'case_b'])
    assert default.parent == Path('runs') and default.name.endswith('_case_a+case_b_tuned.yaml')


def test_tune_output_of_a_bare_name_is_written_in_runs(capsys, tmp_path, monkeypatch):
    # "flexlink tune --output tuned.yaml" wrote into the repository root.
    monkeypatch.chdir(tmp_path)
    code, out, err = _cli(cli_tune, ['tune', CASE_A, '--starts', '1', '--budget', '30',
                                     '--workers', '1', '--no-confirm', '--max-impedance-error',
                                     '50', '--vary', 'EI=0.05', '--wall', '1000', '--output',
                                     'tuned.yaml'], capsys)
    assert code == 0, err
    assert (tmp_path / 'runs' / 'tuned.yaml').is_file()
    assert not (tmp_path / 'tuned.yaml').exists()
    assert f'parameter file: {Path("runs") / "tuned.yaml"}' in out
    assert 'tune: search 1/' in err and ' left' in err

"""``flexlink compare``: several laws on one scenario, one report, the project's own numbers.

The sliding-mode law, the collocated baseline and the example law run case (a) for 2.5 s
(contact at 1.72 s). The report's numbers are checked against independent routes: each run's
own command series, ``flexlink batch --json`` of the same scenario and law, the design check's
spectral radii (``closed_loop.analyze_design``, ``control_law.check_linear_loop``) and the
design's impedance error (``closed_loop.impedance_error_peak``).
"""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.design.closed_loop import (
    analyze_design, closed_loop_matrices, impedance_error_peak, realised_impedance)
from flexlink_impedance_controller.experiments.compare import (
    COMPARE_WALLS, default_output, NOT_LINEAR, resolve_laws, run_laws, sampled_force_response,
    sampled_impedance_error, stability_of, table_rows)
from flexlink_impedance_controller.control.law_interface import (
    check_linear_loop, LawError, load_law, sampled_linear_loop)
from flexlink_impedance_controller.control.sliding_mode import SlidingModeLaw
from flexlink_plant.model import BeamParameters, ModalModel

REPO = Path(__file__).resolve().parents[4]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'
EXAMPLE = 'flexlink_examples.hub_impedance:HubImpedanceLaw'
LAWS = ('sliding_mode', 'collocated_pd', EXAMPLE)
#: The baselines' contact loops are unstable: accepted with a warning, so that they run.
SETS = ['validation.strict=false']
DURATION = 2.5


@pytest.fixture(scope='module')
def compared():
    """The three laws resolved and run once for the module."""
    resolved = resolve_laws(CASE_A, LAWS, SETS, duration=DURATION)
    return run_laws(resolved)


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    """``flexlink compare`` of the three laws: (exit code, folder, its CSV rows)."""
    folder = tmp_path_factory.mktemp('compare') / 'report'
    argv = ['compare', str(CASE_A), '--duration', str(DURATION), '--output', str(folder)]
    for law in LAWS:
        argv += ['--law', law]
    for text in SETS:
        argv += ['--set', text]
    code = main(argv)
    with open(folder / 'compare.csv') as stream:
        rows = list(csv.DictReader(stream))
    return code, folder, rows


def _batch_json(law, capsys, tmp_path):
    code = main(['batch', str(CASE_A), '--duration', str(DURATION), '--json', '--output',
                 str(tmp_path / law.replace(':', '_')), '--set', f'controller.law={law}',
                 '--set', SETS[0]])
    assert code == 0
    return json.loads(capsys.readouterr().out)


def test_the_report_folder_holds_the_figure_the_table_and_the_verdicts(report):
    code, folder, rows = report
    assert code == 0
    assert sorted(p.name for p in folder.iterdir()) == ['compare.csv', 'compare.json',
                                                        'compare.png', 'report.md']
    assert not [p for p in folder.parent.iterdir() if p.name.startswith('.')]  # no temp left
    assert (folder / 'compare.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert [row['law'] for row in rows] == list(LAWS)
    text = (folder / 'report.md').read_text()
    for law in LAWS:
        assert f'`{law}`' in text
    # Every numeric header carries its unit.
    for header in rows[0]:
        if header.startswith(('separations', 'max', 'settling', 'final', 'predicted', 'force',
                              'realised', 'spectral')):
            assert header.endswith(']'), header


def test_the_sliding_mode_row_equals_batch_json_of_the_same_scenario(report, capsys, tmp_path):
    rows = {row['law']: row for row in report[2]}
    for law in ('sliding_mode', 'collocated_pd'):
        summary = _batch_json(law, capsys, tmp_path)
        row = rows[law]
        assert int(row['separations [-]']) == summary['separations']
        assert float(row['max |u| [rad/s^2]']) == summary['max_abs_command']
        assert float(row['final force [N]']) == summary['final_force_n']
        assert float(row['predicted force (eqs. 69-71) [N]']) == summary['predicted_force_n']
        assert float(row['force relative error [-]']) == summary['force_relative_error']
        assert row['stability verdict'] == summary['stability']
    # the built-in laws all run on the compiled engine
    assert rows['sliding_mode']['engine'] == rows['collocated_pd']['engine'] == 'compiled'


def test_max_abs_command_of_the_table_is_the_runs_own(compared):
    rows = table_rows(compared)
    for item, row in zip(compared, rows):
        u = item.ran.result.run.u
        assert row['max |u| [rad/s^2]'] == float(np.max(np.abs(u[np.isfinite(u)])))
        force = item.ran.result.run.force
        contact = np.flatnonzero(force > 0.0)
        assert row['separations [-]'] == int(np.count_nonzero(
            (force[contact[0]:-1] > 0.0) & ~(force[contact[0] + 1:] > 0.0)))
    # The laws differ: a table of one law's numbers three times would pass the above.
    assert rows[0]['max |u| [rad/s^2]'] > 100 * rows[1]['max |u| [rad/s^2]']


def _models(values):
    return ModalModel(BeamParameters.from_values(values), int(values['plant.modes']))


def test_stability_of_the_sliding_mode_law_is_its_design_checks(compared):
    item = compared[0]
    contact = dict(item.parameters.controller, **item.parameters.scenario.contact_gains)
    model = _models(contact)
    design = SlidingModeLaw.check(dict(contact, **{'validation.strict': False}), model)[0]
    analysis = analyze_design(design, model, COMPARE_WALLS)
    for loop in analysis.closed_loop[1:]:
        key = f'spectral radius k_e = {loop.contact_stiffness:g} N/m [-]'
        assert item.stability[key] == pytest.approx(loop.sampled_spectral_radius, abs=1e-12)
    free = SlidingModeLaw.check(item.parameters.controller, model)[1].free
    assert item.stability['spectral radius free [-]'] == pytest.approx(
        free.sampled_spectral_radius, abs=1e-12)
    # The plant corners: 10 % off the nominal plant changes the loop.
    corner = item.stability['spectral radius free, worst of beam.tip_mass +/-10%, '
                            'beam.youngs_modulus +/-10% [-]']
    assert corner != item.stability['spectral radius free [-]']


def test_stability_of_a_linear_law_is_check_linear_loop(compared):
    item = compared[1]
    law = load_law('collocated_pd')
    contact = dict(item.parameters.controller, **item.parameters.scenario.contact_gains)
    model = _models(contact)
    design = law.check(dict(contact, **{'validation.strict': False}), model)[0]
    analysis, warnings = check_linear_loop(law.linear_form(design, model), model,
                                           contact['control.period'], COMPARE_WALLS,
                                           strict=False)
    for k_e, radius in zip(analysis.contact_stiffnesses[1:], analysis.spectral_radii[1:]):
        assert item.stability[f'spectral radius k_e = {k_e:g} N/m [-]'] == radius
        assert radius > 1.0  # the baseline's contact loops are unstable (its doc)
    assert len(warnings) == len(COMPARE_WALLS)


def test_the_sampled_impedance_error_agrees_with_the_designs_for_the_sliding_mode_law():
    values = resolve_laws(CASE_A, ('sliding_mode', 'collocated_pd'), SETS,
                          duration=0.1)[0][1].controller
    model = _models(values)
    design = SlidingModeLaw.check(values, model)[0]
    linear = SlidingModeLaw.linear_form(design, model)
    # Away from the first mode's resonance the sampled loop's response is the continuous one.
    omegas = np.array([0.1, 1.0, 10.0])
    realised, _ = realised_impedance(design, model, omegas)
    sampled = sampled_force_response(linear, model, values['control.period'], omegas)
    assert np.abs(sampled - realised) / np.abs(realised) == pytest.approx(0.0, abs=6e-3)
    # At the resonance the peak is 1 / damping: the sampled loop's first mode is damped a
    # little less (-0.0448 against -0.0481 1/s at 1 ms), its peak higher in that ratio.
    continuous = impedance_error_peak(design, model)
    peak, where = sampled_impedance_error(linear, model, values)

    def first_mode(poles):
        return min((p for p in poles if p.imag > 1.0), key=lambda p: abs(p.imag - 4.0))
    pole_c = first_mode(np.linalg.eigvals(closed_loop_matrices(design, model, 0.0)['A']))
    phi = sampled_linear_loop(linear, model, 0.0, values['control.period'])
    pole_s = first_mode(np.log(np.linalg.eigvals(phi).astype(complex))
                        / values['control.period'])
    assert peak == pytest.approx(continuous.maximum * pole_c.real / pole_s.real, rel=0.01)
    assert where == pytest.approx(pole_s.imag, rel=1e-4)
    assert peak > 1.05 * continuous.maximum  # the ratio matters: the test can fail


def test_a_law_without_linear_form_is_not_checked(tmp_path, monkeypatch):
    (tmp_path / 'opaque_law.py').write_text(
        'from flexlink_examples.hub_impedance import HubImpedanceLaw\n\n\n'
        'class Opaque(HubImpedanceLaw):\n'
        '    @classmethod\n'
        '    def linear_form(cls, design, plant_model):\n'
        '        return None\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    name = 'opaque_law:Opaque'
    resolved = resolve_laws(CASE_A, ('sliding_mode', name), SETS, duration=0.1)
    stability = stability_of(name, resolved[1][1])
    assert stability and set(stability.values()) == {NOT_LINEAR}
    results = run_laws(resolved)
    assert results[1].impedance_error == NOT_LINEAR
    assert math.isfinite(results[0].impedance_error)


@pytest.mark.parametrize('laws, needle', [
    (('sliding_mode',), 'compare needs at least 2 laws'),
    (('sliding_mode', 'sliding_mode'), "--law 'sliding_mode' given twice"),
    (('sliding_mode', 'pid'), "controller.law = 'pid' refused: unknown law"),
    (('sliding_mode', 'nosuchmodule_xyz:Law'),
     'module nosuchmodule_xyz fails to import (ModuleNotFoundError'),
    (('sliding_mode', 'collocated_pd'), 'sampled contact closed loop unstable'),  # strict
])
def test_bad_input_is_one_line_exit_2_before_anything_runs(laws, needle, tmp_path, capsys):
    output = tmp_path / 'report'
    argv = ['compare', str(CASE_A), '--duration', '0.1', '--output', str(output)]
    for law in laws:
        argv += ['--law', law]
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], captured.err
    assert captured.out == ''
    assert not output.exists()
    with pytest.raises(LawError):
        resolve_laws(CASE_A, ('a',), ())


def test_an_existing_output_is_refused_and_the_default_is_never_reused(tmp_path, capsys,
                                                                       monkeypatch):
    output = tmp_path / 'taken'
    output.mkdir()
    (output / 'keep.txt').write_text('mine')
    assert main(['compare', str(CASE_A), '--law', 'sliding_mode', '--law', EXAMPLE,
                 '--output', str(output)]) == 2
    assert 'exists; a report is never overwritten' in capsys.readouterr().err
    assert sorted(p.name for p in output.iterdir()) == ['keep.txt']
    monkeypatch.chdir(tmp_path)
    assert default_output('case_a') == Path('runs/compare_case_a')
    Path('runs/compare_case_a').mkdir(parents=True)
    assert default_output('case_a') == Path('runs/compare_case_a-2')


def test_a_set_of_controller_law_is_refused_the_laws_come_from_law(capsys):
    assert main(['compare', str(CASE_A), '--law', 'sliding_mode', '--law', EXAMPLE,
                 '--set', 'controller.law=collocated_pd']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['flexlink: compare: --set controller.law=collocated_pd refused: the laws '
                   'come from --law']


def test_a_law_whose_plant_stops_is_reported_and_the_others_are_compared(tmp_path, capsys):
    # The sliding-mode law's first command (1049 rad/s^2) takes the state past a bound of
    # 0.2 in the first step; the collocated law's run stays inside it.
    output = tmp_path / 'report'
    code = main(['compare', str(CASE_A), '--duration', '1', '--law', 'sliding_mode', '--law',
                 'collocated_pd', '--set', 'state.max_abs=0.2', '--set', SETS[0],
                 '--output', str(output)])
    assert code == 1
    with open(output / 'compare.csv') as stream:
        rows = {row['law']: row for row in csv.DictReader(stream)}
    assert rows['sliding_mode']['end'].startswith('plant stopped')
    assert rows['sliding_mode']['max |u| [rad/s^2]'] == ''
    assert rows['collocated_pd']['end'] == 'duration 1 s reached'
    assert float(rows['collocated_pd']['max |u| [rad/s^2]']) > 0.0
    assert f'report: {output}' in capsys.readouterr().out

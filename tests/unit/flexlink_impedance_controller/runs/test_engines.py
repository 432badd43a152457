"""The batch engines (``engines``, ``flexlink batch --engine``): the compiled engine is the
reference, bit for bit, on every scenario of the repository; the choice and its fallback.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from flexlink_impedance_controller.runs import blas_check as blascheck
from flexlink_impedance_controller.runs import compiled_engine as fast
from flexlink_impedance_controller.analysis.metrics import summarize
from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.runs.engines import (
    choose_engine, compiled_unsupported, Engine, run_engine)
from flexlink_impedance_controller.runs.folder import json_ready
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.scenario.schema import load_scenario

SCENARIOS = Path(__file__).resolve().parents[4] / 'scenarios'
SERIES = ('t', 'theta', 'theta_dot', 'q', 'q_dot', 'x', 'x_dot', 'force', 'tau', 'u', 'x_d',
          's', 'eta', 'impedance_error')
#: Long enough for the contact and the switch of every scenario (contact near 1.7 s).
DURATION = 2.5


def assert_bit_identical(compiled, reference):
    """Every series, the events, the ending, the gate's faults and the summary."""
    assert compiled.engine is Engine.COMPILED and reference.engine is Engine.REFERENCE
    mine, theirs = compiled.result, reference.result
    for name in SERIES:
        a, b = getattr(mine.run, name), getattr(theirs.run, name)
        assert a.shape == b.shape, name
        # Bit for bit: the same bytes (NaN where NaN, and the sign of zeros too).
        assert a.tobytes() == b.tobytes(), name
    assert mine.run.events == theirs.run.events
    assert (mine.exit_code, mine.reason) == (theirs.exit_code, theirs.reason)
    assert mine.faults == theirs.faults
    assert json.dumps(json_ready(summarize(mine.run)), sort_keys=True) == \
        json.dumps(json_ready(summarize(theirs.run)), sort_keys=True)


@pytest.mark.parametrize('path', sorted(SCENARIOS.glob('*.yaml')), ids=lambda p: p.stem)
def test_every_scenario_bit_identical_on_both_engines(path):
    parameters = resolve_run(load_scenario(path), duration=DURATION)
    assert compiled_unsupported(parameters) is None
    compiled = run_engine(parameters, Engine.COMPILED)
    reference = run_engine(parameters, Engine.REFERENCE)
    assert_bit_identical(compiled, reference)
    assert compiled.result.run.events  # the contact switch is part of what is compared


@pytest.mark.parametrize('sets, plant_sets, duration', [
    (['control.delay_steps=1'], [], DURATION),
    ([], ['beam.youngs_modulus=1.854e11', 'beam.tip_mass=0.726'], DURATION),  # simulated only
    (['command.max_abs=40.0'], [], 1.0),  # the gate refuses commands: its fault counts
], ids=['delay', 'plant-set', 'gate'])
def test_variants_of_the_route_bit_identical(sets, plant_sets, duration):
    parameters = resolve_run(load_scenario(SCENARIOS / 'case_a.yaml'), sets,
                             duration=duration, plant_sets=plant_sets)
    compiled = run_engine(parameters, Engine.COMPILED)
    reference = run_engine(parameters, Engine.REFERENCE)
    assert_bit_identical(compiled, reference)
    if 'command.max_abs=40.0' in sets:
        assert reference.result.faults['command_limit'] > 10


def test_the_kernels_compile_once_for_every_run():
    """The warm-up compiles the signature every run uses: no run compiles again."""
    fast.warm_up()
    assert not fast.needs_compiling()
    scenario = load_scenario(SCENARIOS / 'case_a.yaml')
    fast.run_fast(scenario, duration=0.05)
    fast.run_fast(scenario, ['control.delay_steps=1', 'plant.step=0.0005'], duration=0.05)
    assert len(fast._advance.signatures) == 1
    assert len(blascheck._compiled_products.signatures) == 1


def _summary(folder):
    return json.loads((folder / 'summary.json').read_text())


def test_batch_runs_the_compiled_engine_and_says_so(tmp_path, capsys):
    case = str(SCENARIOS / 'case_a.yaml')
    for engine in ('compiled', 'reference'):
        assert main(['batch', case, '--duration', '0.5', '--engine', engine, '--output',
                     str(tmp_path / engine)]) == 0
    assert main(['batch', case, '--duration', '0.5', '--output', str(tmp_path / 'default')]) == 0
    compiled, reference = _summary(tmp_path / 'compiled'), _summary(tmp_path / 'reference')
    assert _summary(tmp_path / 'default')['batch_engine'] == 'compiled'
    assert (compiled['batch_engine'], reference['batch_engine']) == ('compiled', 'reference')
    assert compiled['engine'] == reference['engine'] == 'batch'
    assert compiled['batch_engine_fallback'] is reference['batch_engine_fallback'] is None
    ignored = ('batch_engine', 'wall_time_s')
    assert {k: v for k, v in compiled.items() if k not in ignored} == \
        {k: v for k, v in reference.items() if k not in ignored}
    assert 'reference engine' not in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(['batch', case, '--engine', 'fast'])
    assert stop.value.code == 2
    assert "invalid choice: 'fast'" in capsys.readouterr().err


def test_what_the_compiled_engine_does_not_cover_runs_on_the_reference(tmp_path, capsys,
                                                                       monkeypatch):
    """One line says why; summary.json names the engine that ran and the reason."""
    monkeypatch.setattr(blascheck, 'blas_agrees', lambda *matrices: False)
    parameters = resolve_run(load_scenario(SCENARIOS / 'case_a.yaml'), duration=0.5)
    reason = compiled_unsupported(parameters)
    assert "numba's BLAS products differ from NumPy's" in reason
    lines = []
    assert choose_engine(parameters, 'compiled', lines.append) == (Engine.REFERENCE, reason)
    assert lines == [f'case_a: the reference engine runs it: {reason}']
    assert choose_engine(parameters, 'reference', lines.append) == (Engine.REFERENCE, None)
    assert main(['batch', str(SCENARIOS / 'case_a.yaml'), '--duration', '0.5', '--output',
                 str(tmp_path / 'b')]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [f'flexlink: batch: case_a: the reference engine runs it: {reason}']
    summary = _summary(tmp_path / 'b')
    assert (summary['batch_engine'], summary['batch_engine_fallback']) == ('reference', reason)


def test_the_compile_line_comes_before_a_first_compilation(monkeypatch):
    monkeypatch.setattr(fast, 'needs_compiling', lambda: True)
    lines = []
    fast.warm_up(lines.append)
    assert len(lines) == 1
    assert lines[0].startswith('compiling the fast engine (once per environment, ~')
    monkeypatch.undo()
    lines.clear()
    fast.warm_up(lines.append)
    assert lines == []


def test_compiled_unsupported_checks_its_input():
    with pytest.raises(TypeError, match='parameters must be RunParameters'):
        compiled_unsupported({'plant.modes': 4})
    assert np.isfinite(fast.COMPILE_TIME_S)


@pytest.mark.parametrize('law', ['collocated_pd', 'lqr_impedance'])
def test_the_baseline_laws_run_compiled_in_batch_and_in_a_sweep_point(tmp_path, law):
    """The built-in baselines: batch runs them compiled; a simulated sweep's point gives the
    reference run's numbers."""
    from flexlink_impedance_controller.runs.reference_engine import run_batch
    from flexlink_impedance_controller.experiments.simulated_sweep import _evaluate_point
    sets = [f'controller.law={law}', 'validation.strict=false']
    case = SCENARIOS / 'case_a.yaml'
    assert compiled_unsupported(resolve_run(load_scenario(case), sets, duration=0.3)) is None
    assert main(['batch', str(case), '--duration', '0.3', *sum((['--set', s] for s in sets), []),
                 '--output', str(tmp_path / 'b')]) == 0
    summary = _summary(tmp_path / 'b')
    assert (summary['batch_engine'], summary['batch_engine_fallback']) == ('compiled', None)
    record = _evaluate_point(load_scenario(case), {'controller.law': law,
                                                   'validation.strict': False}, duration=0.3)
    reference = run_batch(load_scenario(case), sets, 0.3).run
    assert record['status'] == 'ok'
    assert record['peak_force_n'] == float(np.max(reference.force))
    assert record['max_abs_command'] == float(np.nanmax(np.abs(reference.u)))  # (no u at the end)


def test_a_users_law_runs_on_the_reference_in_batch_saying_why(tmp_path, capsys):
    from support.laws import EXAMPLE, EXAMPLE_SETS
    case = SCENARIOS / 'case_a.yaml'
    parameters = resolve_run(load_scenario(case), EXAMPLE_SETS[1::2], duration=0.3)
    reason = compiled_unsupported(parameters)
    assert reason == (f'controller.law = {EXAMPLE}: the compiled engine runs only the built-in '
                      'laws (sliding_mode, collocated_pd, lqr_impedance)')
    assert main(['batch', str(case), '--duration', '0.3', *EXAMPLE_SETS,
                 '--output', str(tmp_path / 'b')]) == 0
    assert f'the reference engine runs it: {reason}' in capsys.readouterr().err
    summary = _summary(tmp_path / 'b')
    assert (summary['batch_engine'], summary['batch_engine_fallback']) == ('reference', reason)

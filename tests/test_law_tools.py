"""The sweeps and the tuner for a law other than the sliding-mode law.

``flexlink sweep --simulate`` runs the example law (from the scenario file) over its own
parameter, each point what ``flexlink batch SCENARIO --set ...`` of that point gives; the
stability map maps a law's linear form; ``flexlink tune`` tunes what a law declares
(``tunable``) and refuses, in one line, a law that declares nothing.
"""

import json
import math
import os
import subprocess
import textwrap

import numpy as np
import pytest

from flexlink_examples.hub_impedance import FORCE_FEEDBACK, HubImpedanceDesign
from flexlink_impedance_controller import fast
from flexlink_impedance_controller.control_law import check_linear_loop
from flexlink_impedance_controller.law_params import law_own_specs
from flexlink_impedance_controller.margins import problem_for_scenarios
from flexlink_impedance_controller.runparams import resolve_run
from flexlink_impedance_controller.runtime import ControllerCore
from flexlink_impedance_controller.scenario import load_scenario
from flexlink_impedance_controller.settings import CONTROLLER_NODE_SPECS, ControllerSettings
from flexlink_impedance_controller.simsweep import parse_axis, read_results, run_simsweep, \
    SimSweep
from flexlink_impedance_controller.sweep import run_sweep
from flexlink_impedance_controller.sweep_law import LawSweepEvaluator
from flexlink_impedance_controller.tune_law import LawMarginEvaluator, tune_law
from flexlink_plant.model import BeamParameters
from rosgraph import executable
from test_law_interface import CASE_A, EXAMPLE, REPO

OWN = FORCE_FEEDBACK.name
DEFAULTS = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}
NOT_COMPARED = {'wall_time_s', 'engine', 'batch_engine', 'batch_engine_fallback', 'claims',
                'bag', 'counts', 'realtime'}


def example_scenario(tmp_path):
    """case (a) with the wall at 8.5 cm (contact at 0.1 s) and the example law."""
    path = tmp_path / 'example.yaml'
    path.write_text(textwrap.dedent(f'''\
        name: example_law
        duration: 0.4
        plant:
          wall.position: 0.085
        free:
          gains:
            controller.law: {EXAMPLE}
            validation.strict: false
          desired: {{kind: ramp, start: 0.08, rate: 0.05}}
        contact:
          detect: {{force_threshold: 0.05, debounce_steps: 3}}
          gains:
            impedance.stiffness: 12.5
          desired: {{kind: constant, offset_from_wall: 0.02}}
        '''))
    return path


def test_a_simulated_sweep_of_the_example_law_equals_flexlink_batch(tmp_path, monkeypatch):
    # The compiled engine's fallback notice is said once per process: said here on a set of
    # this test's own (test_law_interface checks it is said).
    monkeypatch.setattr(fast, '_FALLBACK_SAID', set())
    path = example_scenario(tmp_path)
    scenario = load_scenario(path)
    own = law_own_specs(EXAMPLE)
    sweep = SimSweep(scenario, [parse_axis(f'{OWN}=0:1', own),
                                parse_axis('wall.stiffness=100:1000')], 4)
    computed, total = run_simsweep(sweep, tmp_path / 'sweep', workers=1)
    assert computed == total == 4
    records = read_results(tmp_path / 'sweep')
    radii = {}
    for record in records.values():
        assert record['status'] == 'ok', record
        sets = [f'{name}={value!r}' for name, value in record['parameters'].items()]
        result = subprocess.run(
            [executable('flexlink'), 'batch', str(path), '--json', '--output',
             str(tmp_path / f'batch{record["index"]}'),
             *[arg for text in sets for arg in ('--set', text)]],
            cwd=REPO, capture_output=True, text=True, timeout=120)
        assert result.returncode == record['exit_code'] == 0, result.stderr
        summary = json.loads(result.stdout)
        for key in set(summary) - NOT_COMPARED:
            if key in record:
                assert record[key] == summary[key], key
        assert record['peak_force_n'] > 0.0  # the tip reached the wall
        radii[tuple(record['parameters'].values())] = record['linear_spectral_radius']
    # rho = 0 feeds no force back: the contact loop is no less stable than the free one;
    # rho = 1 (the target impedance) is unstable against both walls (the example's check).
    assert radii[(0.0, 100.0)] < 1.0 and radii[(0.0, 1000.0)] < 1.0
    assert radii[(1.0, 100.0)] > 1.0 and radii[(1.0, 1000.0)] > radii[(1.0, 100.0)]
    for (rho, k_e), radius in radii.items():
        # The verdict: the larger of the free phase's loop and the contact phase's (its
        # gains against the wall), here from the law's own check.
        free = {**DEFAULTS, 'controller.law': EXAMPLE, 'validation.strict': False, OWN: rho,
                'validation.contact_stiffness': [k_e]}
        contact = dict(free, **{'impedance.stiffness': 12.5})
        expected = max(ControllerCore(free).analysis.spectral_radii[0],
                       ControllerCore(contact).analysis.spectral_radii[1])
        assert radius == pytest.approx(expected, rel=1e-12)


def test_the_stability_map_of_a_linear_law_is_its_linear_check():
    values = {**DEFAULTS, 'controller.law': 'collocated_pd', 'validation.strict': False}
    settings = ControllerSettings.from_values(values)
    beam = BeamParameters.from_values(values)
    result = run_sweep(beam, settings, 4, (100.0, 1000.0), axes='kc', points=8,
                       ranges=((5.0, 20.0), (1.0, 3.0)), processes=1, law_values=values)
    assert result.law == 'collocated_pd' and not result.refused
    for i2, damping in enumerate(result.second):
        for i1, stiffness in enumerate(result.first):
            core = ControllerCore({**values, 'impedance.stiffness': float(stiffness),
                                   'impedance.damping': float(damping),
                                   'validation.contact_stiffness': [100.0, 1000.0]})
            free, k100, k1000 = core.analysis.spectral_radii
            assert result.free_radius[i2, i1] == pytest.approx(free, rel=1e-12)
            assert result.radius[0, i2, i1] == pytest.approx(k100, rel=1e-12)
            assert result.radius[1, i2, i1] == pytest.approx(k1000, rel=1e-12)
    # A point the law refuses is recorded with the law's reason (no force feedback, no
    # hub damping: the example's check refuses C = 0).
    evaluator = LawSweepEvaluator({**values, 'controller.law': EXAMPLE, OWN: 1.0}, 4,
                                  (100.0,))
    free, radii, reason = evaluator.spectral_radii(0.06, 0.0, 16.0)
    assert math.isnan(free) and math.isnan(radii[0])
    assert reason.startswith('impedance.damping = 0.0 refused by hub_impedance')


def test_flexlink_sweep_maps_the_example_law_with_its_own_parameter(tmp_path):
    result = subprocess.run(
        [executable('flexlink'), 'sweep', '--set', f'controller.law={EXAMPLE}', '--set',
         f'{OWN}=0', '--points', '16', '--contact-stiffness', '1000', '--processes', '1',
         '--output', str(tmp_path / 'map')], cwd=REPO, capture_output=True, text=True,
        timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'k_e = 1000 N/m: 16 of 16 points stable' in result.stdout
    assert (tmp_path / 'map' / 'stability_map.png').is_file()


def test_tune_finds_the_stable_force_feedback_of_the_example_law(tmp_path):
    scenario = load_scenario(CASE_A)
    sets = [f'controller.law={EXAMPLE}', 'validation.strict=false']
    problem = problem_for_scenarios([scenario], sets=sets)
    result = tune_law(problem, n_starts=2, budget=30)
    best = result.best
    # Independently: the example's check (check_linear_loop of its gain row) on every corner
    # plant, for rho on a grid: the best rho is the grid's best, and stable.
    period = problem.period
    walls = problem.walls
    evaluator = LawMarginEvaluator(problem, result.ranges)

    def worst_radius(rho):
        radii = []
        for _, values in problem.gain_sets:
            design = HubImpedanceDesign(values['impedance.mass'], values['impedance.damping'],
                                        values['impedance.stiffness'], values['beam.length'],
                                        rho)
            for _, plant in evaluator.plants:
                analysis, _ = check_linear_loop(design.linear(plant.n_modes), plant, period,
                                                walls, strict=False)
                radii += analysis.spectral_radii
        return max(radii)

    assert best.spectral_radius == pytest.approx(worst_radius(best.values[OWN]), rel=1e-12)
    assert best.margin_per_s == pytest.approx(-math.log(best.spectral_radius) / period,
                                              rel=1e-12)
    grid = [worst_radius(rho) for rho in np.linspace(0.0, 1.0, 11)]
    assert best.spectral_radius <= min(grid) * (1 + 1e-12)
    assert best.stable and best.margin_per_s > 0.0
    assert result.start.values == {OWN: 1.0} and result.start.spectral_radius > 1.0
    assert len(best.checked) == len(problem.gain_sets) * len(problem.corners) * (1 + len(walls))


def test_flexlink_tune_writes_the_tuned_own_parameter_that_a_run_accepts(tmp_path):
    output = tmp_path / 'tuned.yaml'
    result = subprocess.run(
        [executable('flexlink'), 'tune', str(CASE_A), '--set', f'controller.law={EXAMPLE}',
         '--set', 'validation.strict=false', '--starts', '1', '--budget', '20',
         '--duration', '0.3', '--json', '--output', str(output)], cwd=REPO,
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data['law'] == EXAMPLE and data['stable']
    assert data['confirmation'][0]['exit_code'] == 0
    resolved = resolve_run(load_scenario(CASE_A), params_file=output, check_design=True)
    assert resolved.controller[OWN] == data['values'][OWN]
    assert resolved.controller['controller.law'] == EXAMPLE


OPAQUE = textwrap.dedent('''
    from flexlink_impedance_controller.control_law import ControlLaw
    from flexlink_examples.hub_impedance import HubImpedanceLaw


    class NothingToTune(HubImpedanceLaw):
        tunable = {}


    class NoLinearForm(ControlLaw):
        """The example's law without its linear form (ControlLaw's default)."""

        name = HubImpedanceLaw.name
        parameters = HubImpedanceLaw.parameters
        tunable = HubImpedanceLaw.tunable
        check = HubImpedanceLaw.__dict__['check']
        __init__ = HubImpedanceLaw.__init__
        reset = HubImpedanceLaw.reset
        command = HubImpedanceLaw.command
''')


@pytest.mark.parametrize('command, needle', [
    (['tune', str(CASE_A), '--no-confirm', '--set', 'controller.law=opaque:NothingToTune'],
     "controller.law = 'opaque:NothingToTune' refused: flexlink tune tunes what a law "
     'declares (its tunable attribute), and NothingToTune declares nothing to tune'),
    (['tune', str(CASE_A), '--no-confirm', '--set', 'controller.law=opaque:NoLinearForm'],
     'refused: flexlink tune needs the linear form of the law'),
    (['sweep', '--set', 'controller.law=opaque:NoLinearForm'],
     "controller.law = 'opaque:NoLinearForm' refused: the stability map needs the linear "
     'form of the law'),
])
def test_tools_refuse_a_law_without_what_they_need_in_one_line(tmp_path, monkeypatch,
                                                               command, needle):
    (tmp_path / 'opaque.py').write_text(OPAQUE)
    path = os.environ.get('PYTHONPATH')
    monkeypatch.setenv('PYTHONPATH', str(tmp_path) + (os.pathsep + path if path else ''))
    result = subprocess.run([executable('flexlink'), *command, '--set',
                             'validation.strict=false', '--output', str(tmp_path / 'o')],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
    assert not (tmp_path / 'o').exists()

"""The sweeps and the tuner for a law other than the sliding-mode law.

``flexlink sweep --simulate`` runs the example law (from the scenario file) over its own
parameter, each point what ``flexlink batch SCENARIO --set ...`` of that point gives; the
stability map maps a law's linear form; ``flexlink tune`` tunes what a law declares
(``tunable``) and refuses, in one line, a law that declares nothing.
"""

import json
import os
import subprocess
import textwrap

import pytest

from flexlink_examples.hub_impedance import FORCE_FEEDBACK
from flexlink_impedance_controller.runs import compiled_engine as fast
from flexlink_impedance_controller.control.law_parameters import law_own_specs
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_impedance_controller.experiments.simulated_sweep import (
    parse_axis, read_results, run_simsweep, SimSweep)
from support.rosgraph import executable
from support.laws import CASE_A, EXAMPLE, REPO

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


def test_flexlink_sweep_maps_the_example_law_with_its_own_parameter(tmp_path):
    result = subprocess.run(
        [executable('flexlink'), 'sweep', '--set', f'controller.law={EXAMPLE}', '--set',
         f'{OWN}=0', '--points', '16', '--contact-stiffness', '1000', '--processes', '1',
         '--output', str(tmp_path / 'map')], cwd=REPO, capture_output=True, text=True,
        timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'k_e = 1000 N/m: 16 of 16 points stable' in result.stdout
    assert (tmp_path / 'map' / 'stability_map.png').is_file()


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
    from flexlink_impedance_controller.control.law_interface import ControlLaw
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

"""The control-law interface: loading, bad laws, faults during a run, the example law.

``controller.law`` chooses the law on the one parameter route. A law that cannot be used is
refused before anything starts with one line naming it (exit 2); a law that fails during a run
gives NaN, which the plant's command gate refuses and counts while it holds the last valid
command, the same in the batch engine and the node graph. The example law of ``examples/``
runs in ``flexlink batch`` and in the four-process graph bit for bit, and the compiled engine
falls back to the reference engine for it, saying so once.
"""

import json
import subprocess

import numpy as np
import pytest

from flexlink_impedance_controller.control.core import ControllerCore
from support.rosgraph import executable
from support.run_compare import compare

from support.laws import CASE_A, DEFAULTS, EXAMPLE_SETS, REPO


# --- the interface ------------------------------------------------------------------------


@pytest.mark.parametrize('name, needle', [
    ('pid', "controller.law = 'pid' refused: unknown law"),
    ('broken:Law', 'module broken fails to import (ImportError: needs a GPU)'),
    ('badlaws:NotALaw', 'NotALaw does not implement the control-law interface'),
    ('badlaws:RaisesAtOnce', "controller.law = 'badlaws:RaisesAtOnce' refused: its first "
                             'command raises (RuntimeError: no model of this link)'),
    ('badlaws:NanAtOnce', "controller.law = 'badlaws:NanAtOnce' refused: its first command "
                          'is nan, not a finite number'),
])
def test_bad_laws_exit_2_with_one_line_before_anything_starts(bad_laws, tmp_path, name,
                                                              needle):
    for command in ('batch', 'run'):
        output = tmp_path / f'out_{command}'
        result = subprocess.run(
            [executable('flexlink'), command, str(CASE_A), '--duration', '0.1', '--output',
             str(output), '--set', f'controller.law={name}', '--set',
             'validation.strict=false'], cwd=REPO, capture_output=True, text=True,
            timeout=120)
        assert result.returncode == 2, (command, result.stdout, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], (command, result.stderr)
        assert not output.exists()


def test_a_law_that_fails_during_a_run_gives_the_same_run_in_the_graph(bad_laws, tmp_path):
    code, run, _ = compare(tmp_path, 'case_a.yaml',
                           ['--duration', '0.12', '--set', 'controller.law=badlaws:Flaky',
                            '--set', 'validation.strict=false'])
    assert code == 0
    faults_at = [k for k in range(120) if (k + 1) % 50 in (7, 20, 33)]
    assert list(np.flatnonzero(np.isnan(run.u[:-1]))) == faults_at


# --- linear laws, bumpless helper ---------------------------------------------------------


# --- the example law in every engine ------------------------------------------------------


def test_the_example_law_in_four_processes_equals_batch(tmp_path):
    code, run, summary = compare(tmp_path, 'case_a.yaml',
                                 ['--duration', '0.3', '--processes', *EXAMPLE_SETS])
    assert code == 0
    assert np.all(np.isfinite(run.theta)) and np.all(np.isfinite(run.u[:-1]))
    assert summary['scenario'] == 'case_a'


def test_the_collocated_baseline_switches_at_contact_in_the_graph_as_in_batch(tmp_path):
    # The wall nearer the start: the scenario switches the baseline's gains at 0.6 s (a live
    # parameter change of the controller node, retune between two control instants).
    code, run, _ = compare(tmp_path, 'case_a.yaml',
                           ['--duration', '0.8', '--set', 'controller.law=collocated_pd',
                            '--set', 'validation.strict=false', '--set', 'wall.position=0.1'])
    assert code == 0
    switch = next(e for e in run.events if e['what'] == 'contact_gains')
    assert switch['accepted'] and switch['time_s'] == pytest.approx(0.6)
    assert np.all(np.isfinite(run.impedance_error[:-1])) and np.all(np.isnan(run.s))


def test_flexlink_design_analyses_the_linear_form_of_another_law():
    result = subprocess.run(
        [executable('flexlink'), 'design', '--set', 'controller.law=collocated_pd', '--json',
         '--contact-stiffness', '100'], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result.stderr  # unstable against the wall
    loops = json.loads(result.stdout)['closed_loop']
    values = {**DEFAULTS, 'controller.law': 'collocated_pd', 'validation.strict': False,
              'validation.contact_stiffness': [100.0]}
    radii = ControllerCore(values).analysis.spectral_radii
    measured = [loop['sampled_spectral_radius'] for loop in loops]
    assert measured == pytest.approx(radii, rel=1e-12)
    assert [loop['stable'] for loop in loops] == [True, False]
    result = subprocess.run([executable('flexlink'), 'design', '--set', 'controller.law=pid'],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and 'unknown law' in result.stderr

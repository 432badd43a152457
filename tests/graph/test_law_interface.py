"""The control-law interface: loading, bad laws, faults during a run, the example law.

``controller.law`` chooses the law on the one parameter route. A law that cannot be used is
refused before anything starts with one line naming it (exit 2); a law that fails during a run
gives NaN, which the plant's command gate refuses and counts while it holds the last valid
command, the same in the batch engine and the node graph. The example law of ``examples/``
runs in ``flexlink batch`` and in the four-process graph bit for bit, and the compiled engine
falls back to the reference engine for it, saying so once.
"""

import json
import os
from pathlib import Path
import subprocess
import textwrap

import numpy as np
import pytest

from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from support.rosgraph import executable
from support.run_compare import compare

REPO = Path(__file__).resolve().parents[2]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'
EXAMPLE = 'flexlink_examples.hub_impedance:HubImpedanceLaw'
#: The example's gains are refused against the validation walls (module docstring of the
#: example and docs/writing-a-controller.md): the runs accept them with a warning.
EXAMPLE_SETS = ['--set', f'controller.law={EXAMPLE}', '--set', 'validation.strict=false']
DEFAULTS = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}

BAD_LAWS = textwrap.dedent('''
    import math
    from flexlink_examples.hub_impedance import HubImpedanceLaw


    class NotALaw:
        pass


    class Incomplete(HubImpedanceLaw.__mro__[1]):
        parameters = HubImpedanceLaw.parameters


    class RaisesAtOnce(HubImpedanceLaw):
        def command(self, measurement, desired):
            raise RuntimeError('no model of this link')


    class NanAtOnce(HubImpedanceLaw):
        def command(self, measurement, desired):
            return math.nan


    class Flaky(HubImpedanceLaw):
        """Faults at calls 7 (NaN), 20 (raises) and 33 (inf) of every 50."""

        def __init__(self, design):
            super().__init__(design)
            self.calls = 0

        def command(self, measurement, desired):
            self.calls += 1
            phase = self.calls % 50
            if phase == 7:
                return math.nan
            if phase == 20:
                raise ValueError('lost the plot')
            if phase == 33:
                return math.inf
            return super().command(measurement, desired)
''')


@pytest.fixture
def bad_laws(tmp_path, monkeypatch):
    """A module ``badlaws`` (and ``broken``, which fails to import) on the path, also for
    the subprocesses (PYTHONPATH)."""
    folder = tmp_path / 'laws'
    folder.mkdir()
    (folder / 'badlaws.py').write_text(BAD_LAWS)
    (folder / 'broken.py').write_text('import math\nraise ImportError("needs a GPU")\n')
    monkeypatch.syspath_prepend(str(folder))
    path = os.environ.get('PYTHONPATH')
    monkeypatch.setenv('PYTHONPATH', str(folder) + (os.pathsep + path if path else ''))
    return folder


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

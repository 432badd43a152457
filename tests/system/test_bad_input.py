"""Every bad input and every fault: one clear line, the documented exit code, nothing lost.

Exit codes: 0 done, 1 the run failed, 2 bad input (one line, nothing created), 130
interrupted. Commands run as a user runs them (the ``flexlink`` executable) where start-up or
signals matter, in-process (``cli.main``) elsewhere.
"""

import json
from pathlib import Path
import shutil
import signal
import subprocess
import time

import pytest

from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.runs.folder import RunState, RunStatus
from support.cli import assert_one_line, flexlink
from support.rosgraph import executable, wait_for

REPO = Path(__file__).resolve().parents[2]
CASE_A = str(REPO / 'scenarios' / 'case_a.yaml')


@pytest.mark.parametrize('arguments, needle', [
    (['--set', 'control.period=0.002'], 'spectral radius'),
    (['--set', 'vibration.poles=[-1.0, 2.0, 3.0]'], 'vibration.poles'),
    (['--set', 'plant.modes=0'], 'plant.modes = 0 refused: must be >= design.modes'),
    (['--duration', '1e300'], '--duration'),
    (['--duration', '2000'], 'more than the 1000000'),
    (['--duration', '0.0015'], 'at least 2 plant steps'),
])
def test_refusals_at_run_start_are_one_line_and_leave_no_folder(tmp_path, arguments, needle):
    result = flexlink('run', CASE_A, '--output', str(tmp_path / 'run'), *arguments)
    assert result.returncode == 2
    assert_one_line(result.stderr, needle)
    assert not (tmp_path / 'run').exists()


def test_unstable_parameter_file_is_refused_before_the_run(tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    control.period: 0.002\n')
    result = flexlink('run', CASE_A, '--params-file', str(params), '--output',
                      str(tmp_path / 'run'))
    assert result.returncode == 2
    assert_one_line(result.stderr, 'spectral radius')
    assert not (tmp_path / 'run').exists()


def test_run_status_states_are_the_enum(tmp_path):
    status = RunStatus(tmp_path, 'case_a', 'batch', 1.0)
    assert json.loads((tmp_path / 'status.json').read_text())['state'] == 'running'
    with pytest.raises(ValueError, match='state must be RunState.COMPLETE, FAILED or '
                       "INTERRUPTED, found <RunState.RUNNING: 'running'>"):
        status.finish(RunState.RUNNING, 0, '')
    status.finish(RunState.INTERRUPTED, 130, 'interrupted', 0.5)
    written = json.loads((tmp_path / 'status.json').read_text())
    assert written['state'] == 'interrupted' and written['simulated_s'] == 0.5


def test_closed_standard_output_ends_quietly(tmp_path):
    process = subprocess.Popen([executable('flexlink'), 'design', '--json'],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    process.stdout.read(10)
    process.stdout.close()  # as `| head -c 10` does
    _, err = process.communicate(timeout=120)
    assert b'Traceback' not in err and b'BrokenPipe' not in err
    assert process.returncode in (0, 1)


def _wait_for_numpy(process, timeout=60.0):
    """Wait until ``process`` has loaded NumPy: flexlink's subcommand modules are importing.

    Before that instant the interpreter and the console-script wrapper run, where Python's
    own handler turns SIGINT into a traceback; flexlink's handlers are installed by then.
    """
    maps = Path(f'/proc/{process.pid}/maps')

    def loaded():
        try:
            return '_multiarray_umath' in maps.read_text()
        except OSError:
            return False
    wait_for(loaded, 'flexlink loads NumPy', timeout, process)


@pytest.mark.parametrize('signum, delay', [(signal.SIGINT, 0.0), (signal.SIGINT, 0.5),
                                           (signal.SIGTERM, 0.0), (signal.SIGTERM, 2.5)])
def test_early_signals_exit_130_without_a_traceback(tmp_path, signum, delay):
    process = subprocess.Popen([executable('flexlink'), 'run', CASE_A, '--duration', '5',
                                '--output', str(tmp_path / 'run')], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_numpy(process)
    time.sleep(delay)  # the instant of the signal is what the test varies
    process.send_signal(signum)
    try:
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, (out, err)
    assert 'Traceback' not in err, err
    status = tmp_path / 'run' / 'status.json'
    if status.exists():  # the folder, once created, never looks complete
        assert json.loads(status.read_text())['state'] == 'interrupted'
        assert not (tmp_path / 'run' / 'summary.json').exists()


@pytest.fixture(scope='module')
def small_disk(tmp_path_factory):
    folder = tmp_path_factory.mktemp('tmpfs')
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=2m', 'tmpfs', str(folder)],
                             capture_output=True)
    if mounted.returncode != 0:
        pytest.skip('cannot mount a small tmpfs here')
    yield folder
    subprocess.run(['umount', '-l', str(folder)], capture_output=True)


def test_disk_full_is_one_line_and_keeps_the_closed_files(small_disk, tmp_path):
    # One process: the recorder shut the shared context down under the other nodes
    # ("publisher's context is invalid"), status.json stayed at running and the analysis
    # left a partial figure on the full disk.
    result = flexlink('run', CASE_A, '--duration', '3', '--output', str(small_disk / 'run'),
                      timeout=300)
    output = result.stdout + result.stderr
    assert result.returncode == 1, result.stderr[-2000:]
    assert 'Traceback' not in output and 'FATAL' not in output and 'context' not in output
    assert 'No space left on device' in output and 'flexlink bag repair' in output
    status = json.loads((small_disk / 'run' / 'status.json').read_text())
    assert status['state'] == 'failed' and status['exit_code'] == 1
    assert not list((small_disk / 'run').glob('*.png'))  # nothing half-written
    assert not (small_disk / 'run' / 'summary.json').exists()
    bag = small_disk / 'run' / 'bag'
    assert any(bag.glob('*.mcap'))  # the closed files are kept
    copy = Path(shutil.copytree(bag, tmp_path / 'bag'))  # room to repair it
    repaired = flexlink('bag', 'repair', str(copy))
    assert repaired.returncode == 0, repaired.stderr


def test_a_run_stopped_by_its_timeout_failed(tmp_path, capfd):
    # It exited 2 (bad input) with status.json left at running when the bag held nothing to
    # analyse, or ran on past its timeout.
    folder = tmp_path / 'run'
    code = main(['run', CASE_A, '--duration', '30', '--timeout', '0.05', '--output',
                 str(folder), '--no-figures'])
    assert code == 1, capfd.readouterr().err
    status = json.loads((folder / 'status.json').read_text())
    assert status['state'] == 'failed' and status['exit_code'] == 1
    assert 'did not finish within 0.05 s' in status['end_reason']
    assert status['wall_time_s'] < 30  # a 30 s run that stopped at its timeout, not its end

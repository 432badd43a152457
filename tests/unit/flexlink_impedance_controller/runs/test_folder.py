"""Every bad input and every fault: one clear line, the documented exit code, nothing lost.

Exit codes: 0 done, 1 the run failed, 2 bad input (one line, nothing created), 130
interrupted. Commands run as a user runs them (the ``flexlink`` executable) where start-up or
signals matter, in-process (``cli.main``) elsewhere.
"""

import argparse
import json
import os
from pathlib import Path
import signal
import sys
import time

import pytest

from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.runs.folder import create_run_folder
from flexlink_msgs_py.lockstep import CommandFault, CommandGate, GateMode, SamplingGrid
from flexlink_msgs_py.params import ParameterError
from support.cli import assert_one_line

REPO = Path(__file__).resolve().parents[4]
CASE_A = str(REPO / 'scenarios' / 'case_a.yaml')


def test_output_that_is_a_file_or_not_empty_is_refused(tmp_path, capsys):
    file = tmp_path / 'file'
    file.write_text('x')
    assert main(['batch', CASE_A, '--duration', '0.05', '--output', str(file)]) == 2
    assert_one_line(capsys.readouterr().err, 'exists and is not a folder')
    full = tmp_path / 'full'
    full.mkdir()
    (full / 'keep.txt').write_text('results of an earlier run')
    assert main(['batch', CASE_A, '--duration', '0.05', '--output', str(full)]) == 2
    assert_one_line(capsys.readouterr().err, 'not empty')
    assert (full / 'keep.txt').read_text() == 'results of an earlier run'
    assert main(['batch', CASE_A, '--duration', '0.05', '--output',
                 str(file / 'below')]) == 2
    assert_one_line(capsys.readouterr().err)


def test_two_jobs_with_the_same_name_get_their_own_folders(tmp_path):
    first = create_run_folder(str(tmp_path), 'case_a', False, '_batch')
    second = create_run_folder(str(tmp_path), 'case_a', False, '_batch')
    assert first != second and first.is_dir() and second.is_dir()
    assert second.name.startswith(first.name)


def test_batch_writes_status_and_one_summary(tmp_path, capsys):
    assert main(['batch', CASE_A, '--duration', '0.3', '--output', str(tmp_path / 'b')]) == 0
    folder = tmp_path / 'b'
    status = json.loads((folder / 'status.json').read_text())
    assert status['state'] == 'complete' and status['exit_code'] == 0
    assert status['simulated_s'] == pytest.approx(0.3)
    text = (folder / 'summary.json').read_text()
    summary = json.loads(text, parse_constant=lambda name: pytest.fail(f'{name} in JSON'))
    assert status['wall_time_s'] == summary['wall_time_s'] > 0
    assert summary['exit_code'] == 0 and summary['end_reason'] == 'duration 0.3 s reached'
    assert summary['engine'] == 'batch' and summary['data_gaps_s'] == []


@pytest.mark.parametrize('content, needle', [
    (b'name: caf\xe9\n', 'not UTF-8'),
    (b'name: [unclosed\nfree: {\n', 'line 2'),
    (b'name: a\nname: b\nfree: {desired: {kind: constant, position: 0.1}}\n', 'given twice'),
    (b'name: ../../escape\nfree: {desired: {kind: constant, position: 0.1}}\n', 'run folder'),
    (b'x' * (2 << 20), 'at most'),
])
def test_hostile_scenario_files_are_refused_naming_the_file(tmp_path, capsys, content,
                                                            needle):
    path = tmp_path / 'hostile.yaml'
    path.write_bytes(content)
    assert main(['batch', str(path), '--output', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err
    assert_one_line(err, str(path), needle)
    assert not (tmp_path / 'out').exists()


def test_usage_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as info:
        main(['sweep', '--points', '100000000'])
    assert info.value.code == 2
    assert_one_line(capsys.readouterr().err, 'must be in [1, 1000000]')


class _FinalizerInterrupted:
    """An object whose finalizer receives SIGINT: the handler's ``KeyboardInterrupt`` is raised
    inside ``__del__``, where Python reports it and drops it."""

    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.2)  # the handler runs here, inside the finalizer


def test_an_interrupt_a_finalizer_drops_still_ends_the_command_interrupted(monkeypatch, capsys):
    # A Ctrl-C during flexlink run's start-up once went unseen (the run completed, exit 0):
    # the handler ran inside a finalizer. The interruption is recorded, not only raised.
    from flexlink_impedance_controller.cli import main as cli
    from flexlink_msgs_py import errors
    monkeypatch.setattr(errors, '_INTERRUPTS', [])

    def command(args):
        _FinalizerInterrupted()  # collected at once, the signal handled inside its __del__
        return 0

    class Parser:
        def parse_args(self, argv):
            return argparse.Namespace(func=command)
    monkeypatch.setattr(cli, 'build_parser', Parser)
    dropped = []
    monkeypatch.setattr(sys, 'unraisablehook', lambda report: dropped.append(report.exc_type))
    handlers = {sig: signal.signal(sig, cli._interrupt) for sig in (signal.SIGINT,
                                                                    signal.SIGTERM)}
    try:
        code = cli.main(['whatever'])
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    assert dropped == [KeyboardInterrupt]  # raised inside the finalizer, and dropped there
    assert code == 130
    assert capsys.readouterr().err == 'flexlink: interrupted\n'


def test_a_graph_run_does_not_start_after_an_interrupt(monkeypatch):
    from flexlink_impedance_controller.nodes.graph import safe_stop
    from flexlink_msgs_py import errors
    monkeypatch.setattr(errors, '_INTERRUPTS', [])
    errors.note_interrupt(signal.SIGINT)
    started = []
    with pytest.raises(KeyboardInterrupt):
        with safe_stop():
            started.append(True)
    assert not started


def test_realtime_gate_counts_a_far_future_stamp_and_keeps_taking_commands():
    gate = CommandGate(1e4, GateMode.REALTIME)
    gate.open(5_000_000)
    verdict = gate.offer(5_000_000 + 10 ** 18, 1.0)
    assert verdict.value is None and verdict.fault is CommandFault.FUTURE
    assert gate.offer(5_000_000, 2.0).value == 2.0  # the genuine command is taken
    gate.open(6_000_000)
    assert gate.offer(5_000_000, 3.0).fault is CommandFault.DUPLICATE  # a stamp taken
    assert gate.offer(4_000_000, 3.0).fault is CommandFault.STALE
    assert gate.offer(6_000_000, 4.0).value == 4.0


def test_lockstep_gate_rules():
    gate = CommandGate(5.0, GateMode.LOCKSTEP, initial=0.0)
    assert gate.offer(0, 1.0).fault is CommandFault.FUTURE  # no state yet
    gate.open(1000)
    assert gate.offer(999, 1.0).fault is CommandFault.STALE
    assert gate.offer(1001, 1.0).fault is CommandFault.FUTURE
    too_large = gate.offer(1000, 6.0)
    assert too_large.fault is CommandFault.LIMIT and too_large.value == 0.0
    assert gate.offer(1000, 1.0).fault is CommandFault.DUPLICATE
    gate.open(2000)
    assert gate.offer(2000, 2.5).value == 2.5
    gate.open(3000)
    assert gate.offer(3000, float('nan')).value == 2.5  # the last valid one, held
    with pytest.raises(ValueError, match='command.max_abs'):
        gate.max_abs = float('inf')


def test_sampling_grid():
    grid = SamplingGrid.from_seconds(0.0001, 0.001)
    assert grid.ratio == 10 and grid.is_control_instant(2_000_000)
    assert not grid.is_control_instant(2_100_000)
    with pytest.raises(ParameterError, match='whole multiple of plant.step = 0.0004 s'):
        SamplingGrid.from_seconds(0.0004, 0.001)
    with pytest.raises(ParameterError, match='whole number of nanoseconds'):
        SamplingGrid.from_seconds(1.5e-10, 0.001)


def test_extreme_values_in_range_give_a_design_or_a_refusal(capsys):
    # Every bound of every float parameter of the design: an answer, in bounded time.
    from flexlink_impedance_controller.runs.parameters import resolve_run
    from flexlink_impedance_controller.scenario.schema import load_scenario
    from flexlink_impedance_controller.design.settings import DESIGN_SPECS
    scenario = load_scenario(CASE_A)
    for spec in DESIGN_SPECS:
        if spec.kind is not float or spec.name == 'control.period':
            continue
        for value in (spec.low, spec.high):
            started = time.monotonic()
            try:
                resolve_run(scenario, [f'{spec.name}={value!r}'], duration=0.01)
            except ValueError as error:
                assert spec.name.split('.')[0] in str(error) or 'refused' in str(error)
            assert time.monotonic() - started < 30, spec.name


@pytest.mark.parametrize('value', ['-1', '0', 'nan', 'inf', 'soon'])
def test_a_timeout_that_is_not_a_positive_time_is_refused_before_the_run(tmp_path, capsys,
                                                                         value):
    with pytest.raises(SystemExit) as stop:
        main(['run', CASE_A, '--timeout', value, '--output', str(tmp_path / 'run')])
    assert stop.value.code == 2
    assert_one_line(capsys.readouterr().err, '--timeout')
    assert not (tmp_path / 'run').exists()


def test_a_ros_domain_id_out_of_range_is_refused(tmp_path, capsys, monkeypatch):
    # It said domain 300 was used by another flexlink run, and ran in another one.
    monkeypatch.setenv('ROS_DOMAIN_ID', '300')
    assert main(['run', CASE_A, '--output', str(tmp_path / 'run')]) == 2
    assert_one_line(capsys.readouterr().err, "ROS_DOMAIN_ID='300' refused", '[0, 232]')
    assert not (tmp_path / 'run').exists()

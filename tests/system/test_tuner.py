"""Tests of ``flexlink tune``, its core and the design limits it reports (no rclpy)."""

import dataclasses
from pathlib import Path

import pytest

from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.experiments.margins import problem_for_scenarios
from flexlink_impedance_controller.experiments.tuner import tune

SCENARIOS = Path(__file__).resolve().parents[2] / 'scenarios'


@pytest.fixture(scope='module')
def case_a():
    return load_scenario(SCENARIOS / 'case_a.yaml')


@pytest.fixture(scope='module')
def problem_a(case_a):
    return problem_for_scenarios([case_a])


def test_search_is_deterministic_with_a_seed(problem_a):
    small = dataclasses.replace(problem_a, max_impedance_error=1.5)
    first = tune(small, n_starts=2, budget=12, seed=3, workers=1, bounds=())
    second = tune(small, n_starts=2, budget=12, seed=3, workers=2, bounds=())
    assert first.best.poles == second.best.poles
    assert first.evaluations == second.evaluations == 24
    assert [e.poles for e in first.front] == [e.poles for e in second.front]
    other = tune(small, n_starts=2, budget=12, seed=4, workers=1, bounds=())
    assert other.best.poles != first.best.poles


CASE_A = str(SCENARIOS / 'case_a.yaml')


def test_a_second_ctrl_c_while_tune_stops_ends_it_with_130(tmp_path):
    # A second SIGINT while the pool shut down hung the main process and its workers.
    import os
    import signal
    import subprocess
    import time
    from support.rosgraph import executable, wait_for
    process = subprocess.Popen([executable('flexlink'), 'tune', CASE_A, '--workers', '2',
                                '--no-confirm'], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    children = Path(f'/proc/{process.pid}/task/{process.pid}/children')
    try:
        wait_for(lambda: len(children.read_text().split()) >= 2, 'the pool of two workers',
                 120, process)
        time.sleep(0.5)  # the workers are in their searches
        os.killpg(process.pid, signal.SIGINT)  # Ctrl-C: the whole process group
        time.sleep(0.05)
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == 130, err
    assert 'Traceback' not in err and err.strip().splitlines()[-1] == 'flexlink: interrupted'
    time.sleep(0.5)
    left = subprocess.run(['pgrep', '-g', str(process.pid)], capture_output=True, text=True)
    assert not left.stdout.strip(), left.stdout  # no worker outlived it

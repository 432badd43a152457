"""Tests of full-scenario sweeps (``simsweep``, ``flexlink sweep --simulate``).

Small grids and short runs: each point is checked against the batch engine run the way
``flexlink batch --duration D --set NAME=VALUE`` runs it; the Dask test starts a real local
cluster on 127.0.0.1 (two worker processes) and always closes it.
"""


import pytest

from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.scenario.schema import load_scenario
from flexlink_impedance_controller.experiments.simulated_sweep import (
    parse_axis, read_results, RESULTS_FILE, run_simsweep, SimSweep)
from support.simulated_sweeps import DURATION, SCENARIO, serial_results, small_sweep


@pytest.fixture(scope='module')
def scenario():
    return load_scenario(SCENARIO)


@pytest.fixture(scope='module')
def sweep(scenario):
    return small_sweep(scenario)


@pytest.fixture(scope='module')
def serial(sweep, tmp_path_factory):
    return serial_results(sweep, tmp_path_factory.mktemp('serial'))


def test_local_processes_equal_serial(sweep, serial, tmp_path):
    run_simsweep(sweep, tmp_path, workers=2, chunk_size=1)
    assert read_results(tmp_path) == serial


def test_dask_cluster_equals_local(sweep, serial, tmp_path):
    distributed = pytest.importorskip('distributed')
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host='127.0.0.1', dashboard_address=None,
                                       silence_logs=40)
    try:
        computed, total = run_simsweep(sweep, tmp_path / 'api',
                                       scheduler=cluster.scheduler_address, chunk_size=1)
        # The same through the command line.
        code = main(['sweep', '--simulate', str(SCENARIO), '--axis',
                     'impedance.stiffness=4:16', '--axis', 'wall.stiffness=100:400:log',
                     '--points', '4', '--duration', str(DURATION), '--scheduler',
                     cluster.scheduler_address, '--output', str(tmp_path / 'cli')])
    finally:
        cluster.close()
    assert (computed, total) == (4, 4)
    assert read_results(tmp_path / 'api') == serial
    assert code == 0
    assert read_results(tmp_path / 'cli') == serial


def test_dask_lost_worker_chunk_is_rerun(scenario, tmp_path):
    """A worker killed mid-sweep: its chunk runs again elsewhere; nothing lost or doubled."""
    distributed = pytest.importorskip('distributed')
    import os
    import signal
    import threading

    sweep = SimSweep(scenario, [parse_axis('wall.stiffness=100:400')], 6, 1.0)
    run_simsweep(sweep, tmp_path / 'serial', workers=1)
    expected = read_results(tmp_path / 'serial')
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host='127.0.0.1', dashboard_address=None,
                                       silence_logs=50)
    killed = []

    def kill_one_worker():
        results = tmp_path / 'dask' / RESULTS_FILE
        for _ in range(600):
            if results.exists() and results.stat().st_size > 0:
                break
            threading.Event().wait(0.05)
        nanny = next(iter(cluster.workers.values()))
        process = nanny.process.process if nanny.process is not None else None
        if process is not None and process.pid:
            os.kill(process.pid, signal.SIGKILL)
            killed.append(process.pid)

    killer = threading.Thread(target=kill_one_worker)
    try:
        killer.start()
        computed, total = run_simsweep(sweep, tmp_path / 'dask',
                                       scheduler=cluster.scheduler_address, chunk_size=1)
        killer.join()
    finally:
        killer.join()
        cluster.close()
    assert killed
    assert (computed, total) == (6, 6)
    assert read_results(tmp_path / 'dask') == expected


_REPEATED_SWEEPS = r'''
import sys
from pathlib import Path
from flexlink_impedance_controller.cli.main import main
from flexlink_impedance_controller.runs.compiled_engine import run_fast
from flexlink_impedance_controller.scenario.schema import load_scenario

scenario, root, runs = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
run_fast(load_scenario(scenario), duration=0.01)  # the workers fork a compiled engine
for n in range(runs):
    output = root / f'sweep_{n}'
    code = main(['sweep', '--simulate', scenario, '--axis', 'wall.stiffness=100:400',
                 '--axis', 'impedance.stiffness=10:14', '--points', '4', '--duration', '0.05',
                 '--workers', '2', '--output', str(output)])
    written = [name for name in ('points.jsonl', 'points.csv', 'maps.png')
               if (output / name).is_file()]
    print('run', n, code, len((output / 'points.jsonl').read_text().splitlines()), *written,
          flush=True)
'''


def test_the_full_path_ends_every_time(tmp_path):
    """`sweep --simulate` on two worker processes, start to maps, many times in a row: each
    run writes its tables and maps and returns (the pool's end cannot wait for ever). The
    runs go in a child process that a hang would leave behind its time limit (a failure with
    what was done, not a suite that never ends)."""
    import subprocess
    import sys
    runs = 10
    try:
        done = subprocess.run([sys.executable, '-c', _REPEATED_SWEEPS, str(SCENARIO),
                               str(tmp_path), str(runs)], capture_output=True, text=True,
                              timeout=300)
    except subprocess.TimeoutExpired as error:
        pytest.fail(f'a sweep did not end; runs done: {error.stdout!r}')
    assert done.returncode == 0, done.stderr[-2000:]
    lines = [line for line in done.stdout.splitlines() if line.startswith('run ')]
    assert lines == [f'run {n} 0 4 points.jsonl points.csv maps.png' for n in range(runs)]

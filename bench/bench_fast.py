"""Benchmark of the compiled engine, its floor and full-scenario sweeps (issue 23), one run.

1. ``flexlink batch``'s engine, start-up excluded: case (a) resolved as ``flexlink batch``
   resolves it and run by :func:`flexlink_impedance_controller.runs.engines.run_engine` (the
   compiled engine) for 201 s and for 1 s; the real-time factor is
   200 s / (wall(201 s) - wall(1 s)) (target >= 1,000). The compiled functions are loaded
   first. The run's hand-backs to Python (by cause) are printed with it.
2. The floor: the bare arithmetic of a fused closed-loop step (one matrix-vector product of
   the size plant and controller need together, the saturation, contact and bound checks in
   scalar code, the per-step stores), compiled the same way, per step (a benchmark only);
   target: the engine's step within 3 floors (engine/floor >= 1/3).
3. Each built-in control law (and the example law of ``examples/``, which runs on the
   reference engine) on case (a) for 41 s minus 1 s, compiled and reference, as a real-time
   factor of the simulated time each run reached (a report, no target: the collocated
   baseline's contact loop diverges and the plant stops it before 41 s).
4. The README's ``flexlink sweep --simulate scenarios/case_a.yaml --axis
   wall.stiffness=30:3000:log --axis impedance.stiffness=10:25 --duration 10`` with 2,500
   points (target <= 6 s wall) and 10,000 points (target <= 20 s), ``--workers 2``, as a
   subprocess.
5. What bounds those sweeps from below: the same command with 4 points (the command's own
   time: imports, the compiled functions loaded, the pool, the tables and maps), and a
   seeded sample of the 2,500-point grid run in this process, each point's CPU time, the
   time of its compiled steps alone (``_advance``, the loop that stays bit-identical to the
   reference by calling the same BLAS products) and of its verdicts' FFTs alone (the
   spectrum the dominant-period search is defined on). ``4-point wall + points x compiled
   steps per point / workers`` is what a sweep takes with everything else (the verdicts,
   the set-up, the records) at zero cost; ``points x (compiled steps + FFTs) per point /
   workers`` what it takes with only the arithmetic that bit identity with ``flexlink
   batch`` fixes, start-up excluded too.

OpenBLAS threads are limited to one (unless ``OPENBLAS_NUM_THREADS`` is set). The load
average is printed with the figures: on a machine shared with other jobs they are upper
bounds. Each engine and floor figure is the best of ``--repeat`` runs (at least 5).

Usage: ``python bench/bench_fast.py [--repeat N] [--skip-large]``. Prints the figures last;
exits 1 when a target is missed.
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402  (after the thread setting)
from numba import njit  # noqa: E402

from flexlink_impedance_controller.runs.engines import (  # noqa: E402
    choose_engine, Engine, prepare_compiled, run_engine)
from flexlink_impedance_controller.runs.parameters import resolve_run  # noqa: E402
from flexlink_impedance_controller.scenario.schema import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'scenarios' / 'case_a.yaml'
#: Real-time factor of one run, start-up excluded [-].
TARGET_RTF = 1000.0
#: The engine's speed against the floor's, at least [-].
TARGET_FLOOR_RATIO = 1.0 / 3.0
#: Sweep wall times [s] by points (10 s each).
TARGET_SWEEP = {2500: 6.0, 10000: 20.0}
#: The README's sweep axes and its worker processes.
SWEEP_AXES = ('wall.stiffness=30:3000:log', 'impedance.stiffness=10:25')
SWEEP_WORKERS = 2


@njit(cache=True)
def _fused_floor(matrix, y, steps, n_states, record):
    """``steps`` fused steps: out = matrix @ [y, inputs]; checks; stores; y = out[:n]."""
    rows, columns = matrix.shape
    size = y.size
    full = np.zeros(columns)
    full[size:] = 1e-3
    out = np.empty(rows)
    events = 0
    for k in range(steps):
        for i in range(size):
            full[i] = y[i]
        for i in range(rows):
            acc = 0.0
            for j in range(columns):
                acc += matrix[i, j] * full[j]
            out[i] = acc
        # Saturation of s / phi, contact rows, state bound: scalar checks.
        if abs(out[size]) > 1.0:
            events += 1
        for i in range(size + 1, rows):
            if out[i] > 0.0:
                events += 1
        for i in range(n_states):
            if abs(out[i]) > 1e3:
                events += 1
            record[k, i] = out[i]
        for i in range(size):
            y[i] = out[i]
    return events


def floor_per_step(n_states=10, steps=200_000, repeat=5):
    """Wall time per fused step [s] and the matrix shape used.

    Rows: the plant state, eta, sigma, u, x, x', f, s, the impedance error and four sub-grid
    event rows; columns: that state plus x_d, x_d', x_d'', sat, 1.
    """
    size = n_states + 2
    rows = size + 6 + 4
    columns = size + 5
    rng = np.random.default_rng(0)
    matrix = rng.standard_normal((rows, columns)) * 0.05
    matrix[:size, :size] += 0.5 * np.eye(size)
    record = np.empty((steps, n_states))
    _fused_floor(matrix, np.ones(size), 10, n_states, record)
    best = float('inf')
    for _ in range(repeat):
        y = np.ones(size)
        start = time.perf_counter()
        _fused_floor(matrix, y, steps, n_states, record)
        best = min(best, (time.perf_counter() - start) / steps)
    return best, (rows, columns)


def _batch_run(scenario, duration, sets=(), engine=Engine.COMPILED):
    """``flexlink batch SCENARIO --duration D``'s run, without its files: (wall [s], result)."""
    start = time.perf_counter()
    parameters = resolve_run(scenario, sets, None, duration)
    engine, _ = choose_engine(parameters, engine)  # a user's law: the reference
    result = run_engine(parameters, engine).result
    return time.perf_counter() - start, result


#: The laws of figure 3: the built-in ones and the example law.
LAWS = ('sliding_mode', 'collocated_pd', 'lqr_impedance',
        'flexlink_examples.hub_impedance:HubImpedanceLaw')


def law_rtfs(repeat):
    """``{law: {engine: best real-time factor}}`` on case (a), 41 s minus 1 s (figure 3)."""
    scenario = load_scenario(SCENARIO)
    factors = {}
    for law in LAWS:
        sets = (f'controller.law={law}', 'validation.strict=false')
        built_in = ':' not in law  # a user's law runs on the reference engine only
        for engine in (Engine.COMPILED, Engine.REFERENCE) if built_in else (Engine.REFERENCE,):
            _batch_run(scenario, 1.0, sets, engine)  # loaded and designed once first
            best = 0.0
            for _ in range(repeat):
                short, _ = _batch_run(scenario, 1.0, sets, engine)
                long, result = _batch_run(scenario, 41.0, sets, engine)
                best = max(best, (float(result.run.t[-1]) - 1.0) / (long - short))
            factors.setdefault(law, {})[engine.value] = best
    return factors


def engine_rtf(repeat):
    """Real-time factors of ``repeat`` measurements (201 s run minus 1 s run)."""
    scenario = load_scenario(SCENARIO)
    prepare_compiled(print)
    _batch_run(scenario, 1.0)  # the compiled functions and the plant's levels loaded
    factors = []
    for _ in range(repeat):
        short, _ = _batch_run(scenario, 1.0)
        long, result = _batch_run(scenario, 201.0)
        if result.exit_code != 0:
            raise SystemExit(f'case (a) 201 s ended early: {result.reason}')
        factors.append(200.0 / (long - short))
    return factors, short, result.run.metadata


def load_average():
    """The 1, 5 and 15 minute load averages, as text."""
    return ' '.join(f'{value:.2f}' for value in os.getloadavg())


def sweep_wall(points):
    """Wall time of ``flexlink sweep --simulate`` with ``points`` points of 10 s [s]."""
    with tempfile.TemporaryDirectory() as folder:
        command = [str(Path(sys.executable).with_name('flexlink')), 'sweep', '--simulate',
                   str(SCENARIO), *(part for axis in SWEEP_AXES for part in ('--axis', axis)),
                   '--points', str(points), '--duration', '10',
                   '--workers', str(SWEEP_WORKERS), '--output', str(Path(folder) / 'sweep')]
        start = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - start
        if result.returncode != 0:
            raise SystemExit(f'sweep failed ({result.returncode}): {result.stderr[-2000:]}')
        summary = result.stdout.strip().splitlines()[0]
    return wall, summary


def sweep_point_costs(sample=200, seed=0):
    """Per point of the README's 2,500-point grid, ``sample`` drawn points in this process:
    ``(mean CPU ms, mean ms in the compiled steps, mean ms in the verdicts' FFTs, points
    run)`` (refused points count with their cost). The compiled steps are timed around each
    call of ``_advance``, the FFTs around each ``numpy.fft.rfft`` (only the verdicts'
    dominant-period search calls it): the two parts of a point whose arithmetic bit identity
    with ``flexlink batch`` fixes (the BLAS products of the reference engine, the spectrum
    the verdicts are defined on)."""
    import random
    from flexlink_impedance_controller.experiments import simulated_sweep
    from flexlink_impedance_controller.runs import compiled_engine

    scenario = load_scenario(SCENARIO)
    axes = [simulated_sweep.parse_axis(axis) for axis in SWEEP_AXES]
    points = list(enumerate(simulated_sweep.grid_points(axes, 2500)))
    drawn = random.Random(seed).sample(points, sample)
    simulated_sweep._evaluate_chunk(scenario, drawn[:4], 10.0)  # loaded and warmed first
    spent = {'steps': 0.0, 'fft': 0.0}

    def timed(function, part):
        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                spent[part] += time.perf_counter() - start
        return call
    advance, rfft = compiled_engine._advance, np.fft.rfft
    compiled_engine._advance = timed(advance, 'steps')
    np.fft.rfft = timed(rfft, 'fft')
    try:
        start = time.process_time()
        records = simulated_sweep._evaluate_chunk(scenario, drawn, 10.0)
        cpu = time.process_time() - start
    finally:
        compiled_engine._advance, np.fft.rfft = advance, rfft
    ran = sum(record['status'] == 'ok' for record in records)
    return (1e3 * cpu / sample, 1e3 * spent['steps'] / sample, 1e3 * spent['fft'] / sample,
            ran)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--skip-large', action='store_true',
                        help='skip the 10,000-point sweep (about 4 minutes)')
    args = parser.parse_args()
    missed = []
    loads = {'start': load_average()}
    factors, short, metadata = engine_rtf(max(args.repeat, 5))
    loads['engine'] = load_average()
    floor, shape = floor_per_step(repeat=max(args.repeat, 5))
    loads['floor'] = load_average()
    laws = law_rtfs(args.repeat)
    loads['laws'] = load_average()
    per_step = 1.0 / (max(factors) * 1000.0)
    ratio = floor / per_step
    point_cpu, point_steps, point_fft, ran = sweep_point_costs()
    loads['points'] = load_average()
    fixed, _ = sweep_wall(4)
    sweeps = {}
    for points in sorted(TARGET_SWEEP):
        if points > 2500 and args.skip_large:
            continue
        sweeps[points] = sweep_wall(points)
        loads[f'sweep {points}'] = load_average()
    print(f'load average (1, 5, 15 min) at the start {loads["start"]}, after the engine '
          f'{loads["engine"]}, after the floor {loads["floor"]}')
    print(f'batch engine, case (a), 1 ms step, 201 s run minus 1 s run ({short:.3f} s): '
          f'real-time factor {min(factors):.0f} to {max(factors):.0f}, best '
          f'{max(factors):.0f} (target >= {TARGET_RTF:.0f}); {per_step * 1e6:.2f} us per step; '
          f'hand-backs to Python {metadata["hand_backs"]}, contact changes located '
          f'compiled {metadata["compiled_contact_changes"]}')
    if max(factors) < TARGET_RTF:
        missed.append('batch engine real-time factor')
    print(f'floor: fused step {shape[0]} x {shape[1]} with checks and stores: '
          f'{floor * 1e9:.0f} ns per step (real-time factor {1e-3 / floor:.0f}); '
          f'engine/floor = {ratio:.3f} (the engine takes {1.0 / ratio:.1f} floors per step; '
          f'target >= {TARGET_FLOOR_RATIO:.3f})')
    if ratio < TARGET_FLOOR_RATIO:
        missed.append('engine against the floor')
    for law, by_engine in laws.items():
        print(f'controller.law = {law}, case (a), 41 s minus 1 s: real-time factor '
              + ', '.join(f'{engine} {factor:.0f}' for engine, factor in by_engine.items())
              + f' (load after {loads["laws"]})')
    for points, (wall, summary) in sweeps.items():
        target = TARGET_SWEEP[points]
        print(f'sweep --simulate case_a {" ".join(SWEEP_AXES)}, {points} points of 10 s, '
              f'{SWEEP_WORKERS} processes: {wall:.1f} s wall (target <= {target:.0f} s; load '
              f'after {loads[f"sweep {points}"]}): {summary}')
        if wall > target:
            missed.append(f'sweep {points}')
    print(f'sweep points, 200 drawn from the 2,500-point grid ({ran} run, the rest refused), '
          f'one process: {point_cpu:.1f} ms of CPU per point, of which the compiled steps '
          f'{point_steps:.1f} ms and the FFTs of its verdicts {point_fft:.1f} ms (load after '
          f'{loads["points"]}); the command with 4 points: {fixed:.1f} s wall')
    for points, target in sorted(TARGET_SWEEP.items()):
        bound = fixed + points * point_steps * 1e-3 / SWEEP_WORKERS
        floor_only = points * (point_steps + point_fft) * 1e-3 / SWEEP_WORKERS
        print(f'  {points} points on {SWEEP_WORKERS} processes (target <= {target:.0f} s): '
              f'{fixed + points * point_cpu * 1e-3 / SWEEP_WORKERS:.1f} s at the CPU per point; '
              f'{bound:.1f} s with all but the compiled steps at zero cost; {floor_only:.1f} s '
              f'for the compiled steps and the FFTs alone, start-up excluded')
    if missed:
        print('MISSED: ' + ', '.join(missed))
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())

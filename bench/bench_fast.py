"""Benchmark of the compiled engine and of full-scenario sweeps (issue "Simulation at scale").

1. Engine speed, start-up excluded: case (a) run for 201 s and for 1 s with
   :func:`flexlink_impedance_controller.runs.compiled_engine.run_fast`; the real-time factor is
   200 s / (wall(201 s) - wall(1 s)) (target >= 500). The compiled function is loaded first.
2. The floor: the bare arithmetic of a fused closed-loop step (one matrix-vector product of
   the size plant and controller need together, the saturation, contact and bound checks in
   scalar code, the per-step stores), compiled the same way, per step.
3. ``flexlink sweep --simulate scenarios/case_a.yaml`` (default axes) with 2,500 points of 10 s
   (target < 60 s wall) and 10,000 points (target < 240 s), as a subprocess on all cores.

OpenBLAS threads are limited to one (unless ``OPENBLAS_NUM_THREADS`` is set).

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

from flexlink_impedance_controller.runs.compiled_engine import run_fast  # noqa: E402
from flexlink_impedance_controller.scenario.schema import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'scenarios' / 'case_a.yaml'
#: Real-time factor of one run, start-up excluded [-].
TARGET_RTF = 500.0
#: Sweep wall times [s] by points (10 s each).
TARGET_SWEEP = {2500: 60.0, 10000: 240.0}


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


def engine_rtf(repeat):
    """Real-time factors of ``repeat`` measurements (201 s run minus 1 s run)."""
    scenario = load_scenario(SCENARIO)
    run_fast(scenario, duration=1.0)  # load the compiled function
    factors = []
    for _ in range(repeat):
        start = time.perf_counter()
        run_fast(scenario, duration=1.0)
        short = time.perf_counter() - start
        start = time.perf_counter()
        result = run_fast(scenario, duration=201.0)
        long = time.perf_counter() - start
        if result.exit_code != 0:
            raise SystemExit(f'case (a) 201 s ended early: {result.reason}')
        factors.append(200.0 / (long - short))
    return factors, short


def sweep_wall(points):
    """Wall time of ``flexlink sweep --simulate`` with ``points`` points of 10 s [s]."""
    with tempfile.TemporaryDirectory() as folder:
        command = [str(Path(sys.executable).with_name('flexlink')), 'sweep', '--simulate',
                   str(SCENARIO), '--points', str(points), '--duration', '10',
                   '--output', str(Path(folder) / 'sweep')]
        start = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - start
        if result.returncode != 0:
            raise SystemExit(f'sweep failed ({result.returncode}): {result.stderr[-2000:]}')
        summary = result.stdout.strip().splitlines()[0]
    return wall, summary


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--skip-large', action='store_true',
                        help='skip the 10,000-point sweep (about 4 minutes)')
    args = parser.parse_args()
    missed = []
    factors, short = engine_rtf(args.repeat)
    floor, shape = floor_per_step()
    per_step = 1.0 / (max(factors) * 1000.0)
    sweeps = {}
    for points in sorted(TARGET_SWEEP):
        if points > 2500 and args.skip_large:
            continue
        sweeps[points] = sweep_wall(points)
    print(f'engine, case (a), 1 ms step, 201 s run minus 1 s run ({short:.3f} s): real-time '
          f'factor {min(factors):.0f} to {max(factors):.0f} (target >= {TARGET_RTF:.0f}); '
          f'best {per_step * 1e6:.2f} us per step')
    if max(factors) < TARGET_RTF:
        missed.append('engine real-time factor')
    print(f'floor: fused step {shape[0]} x {shape[1]} with checks and stores: '
          f'{floor * 1e9:.0f} ns per step (real-time factor {1e-3 / floor:.0f}); the engine '
          f'takes {per_step / floor:.1f}x the floor')
    for points, (wall, summary) in sweeps.items():
        target = TARGET_SWEEP[points]
        print(f'sweep --simulate case_a, {points} points of 10 s, {os.cpu_count()} cores: '
              f'{wall:.1f} s wall (target < {target:.0f} s): {summary}')
        if wall >= target:
            missed.append(f'sweep {points}')
    if missed:
        print('MISSED: ' + ', '.join(missed))
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())

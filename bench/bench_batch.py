"""Benchmark of ``flexlink batch``'s engine (issue 5, target 3).

Times :func:`flexlink_impedance_controller.runs.reference_engine.run_batch` on
``scenarios/case_a.yaml``
(5 s at 1 kHz, 4 plant modes), best of several runs, and reports the real-time factor
(simulated seconds per wall second; target >= 200). The per-step cost of the plant step and
of the controller's compute are measured separately, by replaying the run's own commands and
measurements, against the bare matrix-vector products they need (``propagator @ w`` for the
plant, ``C_A @ z`` for the controller), timed the same way (a Python loop over the steps).

OpenBLAS threads are limited to one (unless ``OPENBLAS_NUM_THREADS`` is set): the matrices are
tiny, and on a busy 2-core machine an idle-spinning BLAS worker thread slows the loop.

Both engines of ``flexlink batch`` (issue 23: the compiled one by default) are also timed on
the route ``flexlink batch`` takes
(:func:`~flexlink_impedance_controller.runs.parameters.resolve_run`
then :func:`~flexlink_impedance_controller.runs.engines.run_engine`): case (a) for 201 s minus 1 s,
so that start-up does not count, as a real-time factor (printed, not part of the exit code).

Usage: ``python bench/bench_batch.py [--repeat N]``. Prints the figures last; exits 1 when the
target is missed.
"""

import argparse
import os
from pathlib import Path
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402  (after the thread setting)

from flexlink_impedance_controller.runs.reference_engine import run_batch  # noqa: E402
from flexlink_impedance_controller.runs.engines import (  # noqa: E402
    choose_engine, Engine, run_engine)
from flexlink_impedance_controller.runs.parameters import resolve_run  # noqa: E402
from flexlink_impedance_controller.control.core import ControllerCore  # noqa: E402
from flexlink_impedance_controller.scenario.schema import load_scenario  # noqa: E402
from flexlink_plant.plant import plant_from_values  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / 'scenarios' / 'case_a.yaml'
#: Real-time factor to reach [-] (issue 5, target 3: "at least 200 times faster than real time").
TARGET_RTF = 200.0
#: Wall time per simulated second the issue gives alongside [s]. Note: 25 ms per simulated
#: second is a real-time factor of 40, not 200; both are reported, the exit code uses the
#: real-time factor.
TARGET_WALL_PER_SECOND = 25e-3


def best_of(function, repeat):
    """Smallest wall time of ``repeat`` calls of ``function()`` [s]."""
    best = float('inf')
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def plant_for(result):
    """A fresh plant with the run's parameters, reset to the run's initial state."""
    values = result.plant_values
    return plant_from_values(values), values['initial.tip_position']


def engine_factors(scenario, engine, repeat):
    """Real-time factors of ``flexlink batch``'s run on ``engine``: 200 s / (wall of 201 s
    minus wall of 1 s), ``repeat`` times; and the wall of the 1 s run [s]."""
    long_run = resolve_run(scenario, duration=201.0)
    short_run = resolve_run(scenario, duration=1.0)
    used, fallback = choose_engine(long_run, engine)  # compiled or loaded: not timed
    if used is not engine:
        raise SystemExit(f'bench_batch: the {engine.value} engine cannot run here: {fallback}')
    factors = []
    for _ in range(repeat):
        start = time.perf_counter()
        run_engine(short_run, engine)
        short = time.perf_counter() - start
        start = time.perf_counter()
        result = run_engine(long_run, engine).result
        long = time.perf_counter() - start
        if result.exit_code != 0:
            raise SystemExit(f'bench_batch: case (a) 201 s ended early: {result.reason}')
        factors.append(200.0 / (long - short))
    return factors, short


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=7, help='runs per figure (best kept)')
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f'--repeat must be >= 1, found {args.repeat}')
    scenario = load_scenario(SCENARIO)
    result = run_batch(scenario)  # warm-up, and the run replayed below
    if result.exit_code != 0:
        print(f'bench_batch: case (a) did not run to its end: {result.reason}', file=sys.stderr)
        return 1
    run = result.run
    simulated = float(run.t[-1])
    wall_batch = best_of(lambda: run_batch(scenario), args.repeat)
    wall_setup = best_of(lambda: run_batch(scenario, duration=0.002), args.repeat)
    rtf = simulated / wall_batch

    # Plant: replay the run's commands on a fresh plant (contact events included).
    commands = [float(u) for u in run.u[:-1]]
    n_steps = len(commands)
    plant, tip = plant_for(result)

    def plant_steps():
        plant.reset(tip)
        step = plant.step
        for u in commands:
            step(u)

    plant_step = best_of(plant_steps, args.repeat) / n_steps
    propagator = plant._full_step[0][0]
    w = np.concatenate((plant.state, [0.0, 1.0]))

    def bare_plant():
        for _ in commands:
            propagator @ w

    bare_plant_step = best_of(bare_plant, args.repeat) / n_steps

    # Controller: replay the run's free-phase measurements into the law (no switch).
    core = ControllerCore(result.controller_values)
    law = core.law
    free = run.t < run.events[0]['time_s'] if run.events else np.ones(run.t.size, bool)
    rows = [(float(run.x[k]), float(run.x_dot[k]), run.q[k].copy(), run.q_dot[k].copy(),
             float(run.force[k]), float(run.x_d[k]), 0.05, 0.0)
            for k in np.nonzero(free)[0]]

    def controller_steps():
        law.reset()
        compute = core.compute
        for row in rows:
            compute(*row)

    controller_step = best_of(controller_steps, args.repeat) / len(rows)
    c_a = law._CA
    z = np.zeros(c_a.size)

    def bare_controller():
        for _ in rows:
            c_a @ z

    bare_controller_step = best_of(bare_controller, args.repeat) / len(rows)

    engines = {engine: engine_factors(scenario, engine, max(1, min(args.repeat, 3)))
               for engine in (Engine.REFERENCE, Engine.COMPILED)}

    met = rtf >= TARGET_RTF
    print(f'machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, '
          f'OPENBLAS_NUM_THREADS={os.environ.get("OPENBLAS_NUM_THREADS")}')
    print(f'case (a): {simulated:g} s simulated, {n_steps} steps, {len(run.events)} scenario '
          f'events, exit code {result.exit_code}')
    per_second = wall_batch / simulated
    print(f'batch wall time (best of {args.repeat}): {wall_batch * 1e3:.1f} ms '
          f'= {per_second * 1e3:.1f} ms per simulated second (issue: < '
          f'{TARGET_WALL_PER_SECOND * 1e3:.0f} ms: '
          + ('met' if per_second < TARGET_WALL_PER_SECOND else 'MISSED') + ')')
    print(f'  of which setup (parameters, models, design and validation): '
          f'{wall_setup * 1e3:.1f} ms')
    print(f'  per step, all in: {wall_batch / n_steps * 1e6:.2f} us')
    print(f'plant step: {plant_step * 1e6:.2f} us per step; bare propagator @ w '
          f'({propagator.shape[0]}x{propagator.shape[1]}): {bare_plant_step * 1e6:.2f} us '
          f'(ratio {plant_step / bare_plant_step:.1f})')
    print(f'controller compute: {controller_step * 1e6:.2f} us per step; bare C_A @ z '
          f'({c_a.size}): {bare_controller_step * 1e6:.2f} us '
          f'(ratio {controller_step / bare_controller_step:.1f})')
    print(f'real-time factor: {rtf:.0f}x (target >= {TARGET_RTF:.0f}x): '
          + ('met' if met else 'MISSED'))
    for engine, (factors, short) in engines.items():
        print(f'flexlink batch, {engine.value} engine, case (a) 201 s minus 1 s '
              f'({short * 1e3:.0f} ms): {min(factors):.0f} to {max(factors):.0f}x real time '
              f'({len(factors)} runs)')
    reference, compiled = (max(engines[e][0]) for e in (Engine.REFERENCE, Engine.COMPILED))
    print(f'  compiled / reference: {compiled / reference:.1f} (best of each)')
    return 0 if met else 1


if __name__ == '__main__':
    sys.exit(main())

"""Benchmark of ``flexlink sweep`` (issue 5, target 4): 10,000 grid points in under 10 s.

Runs the default map (target-impedance poles 50 x 50, wall stiffnesses 0, 100, 1000,
10000 N/m, the paper's controller) with one worker process per core, and prints points per
second and the wall time (pool start-up included, PNG and CSV writing excluded). Exits 1 when
over 10 s.

Usage: ``python bench/bench_sweep.py [--points N] [--processes P]``. Prints the figures last.
"""

import argparse
import os
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from flexlink_impedance_controller.design.settings import ControllerSettings  # noqa: E402
from flexlink_impedance_controller.experiments.stability_map import (  # noqa: E402
    boundary_summary, DEFAULT_POINTS, run_sweep)
from flexlink_plant.model import PAPER_BEAM  # noqa: E402

#: Wall time allowed for the default map [s].
TARGET_SECONDS = 10.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--points', type=int, default=DEFAULT_POINTS)
    parser.add_argument('--processes', type=int, default=None)
    args = parser.parse_args(argv)
    settings = ControllerSettings.defaults(impedance_damping=1.8, impedance_stiffness=12.5)
    start = time.perf_counter()
    result = run_sweep(PAPER_BEAM, settings, 4, points=args.points, processes=args.processes)
    elapsed = time.perf_counter() - start
    for line in boundary_summary(result):
        print(line)
    met = elapsed < TARGET_SECONDS
    print(f'machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, processes '
          f'{args.processes or os.cpu_count()}')
    print(f'sweep: {result.n_points} points in {elapsed:.2f} s = '
          f'{result.n_points / elapsed:.0f} points/s (target < {TARGET_SECONDS:g} s): '
          + ('met' if met else 'MISSED'))
    return 0 if met else 1


if __name__ == '__main__':
    sys.exit(main())

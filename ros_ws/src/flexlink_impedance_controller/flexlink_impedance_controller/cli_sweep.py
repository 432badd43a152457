"""``sweep`` subcommand: stability map of the sampled closed loop over impedance and wall.

For each grid point of the target impedance (its two real poles p1, p2 with M fixed, or K and
C) the sliding surface is designed and the sampled closed loop's spectral radius at
``control.period`` is taken in free motion and against each wall stiffness. Writes
``stability_map.csv`` (one row per grid point) and ``stability_map.png`` (one panel per wall
stiffness) into ``--output`` (default ``runs/sweep_<timestamp>``); progress on stderr.
Parameters are resolved as for ``design``: defaults, ``--params-file``, ``--set``. Exit codes:
0 written, 2 bad input.
"""

import math
import os
from pathlib import Path
import sys
import time

from flexlink_msgs_py.params import ParameterError, resolve_parameters
from flexlink_plant.model import BeamParameters

from .cli_design import NODE_NAME
from .design import DesignError
from .settings import ControllerSettings, DESIGN_SPECS
from .sweep import (AXES, boundary_summary, DEFAULT_POINTS, DEFAULT_RANGES,
                    DEFAULT_STIFFNESSES, impedance_of, run_sweep, write_csv, write_png)

__all__ = ['register', 'run']


def register(subparsers):
    """Add the ``sweep`` subcommand to an argparse subparsers object."""
    parser = subparsers.add_parser(
        'sweep', help='stability map over target impedance and wall stiffness',
        description=__doc__)
    parser.add_argument('--params-file', metavar='FILE', default=None,
                        help='ROS 2 parameter YAML (sections /** and impedance_controller)')
    parser.add_argument('--set', metavar='NAME=VALUE', action='append', default=[],
                        dest='sets', help='override a controller, beam.* or plant.modes '
                        'parameter (repeatable); impedance.mass is the fixed M (default '
                        'the contact set, 0.06 kg)')
    parser.add_argument('--contact-stiffness', metavar='K', action='append', type=float,
                        default=None, dest='contact_stiffness',
                        help='wall stiffness k_e [N/m] of one panel (repeatable; default '
                        + ', '.join(f'{k:g}' for k in DEFAULT_STIFFNESSES) + '; 0 is free '
                        'motion)')
    parser.add_argument('--axes', choices=AXES, default='poles',
                        help="'poles': the two real impedance poles p1, p2 [rad/s]; 'kc': "
                        'K [N/m] and C [N s/m] (default poles)')
    parser.add_argument('--points', type=int, default=DEFAULT_POINTS,
                        help=f'grid points in total over all panels (default {DEFAULT_POINTS})')
    parser.add_argument('--range', type=float, nargs='+', metavar='VALUE', default=None,
                        dest='ranges', help='LOW HIGH (both axes) or LOW1 HIGH1 LOW2 HIGH2; '
                        f'default poles {DEFAULT_RANGES["poles"][0]}, kc K '
                        f'{DEFAULT_RANGES["kc"][0]} C {DEFAULT_RANGES["kc"][1]}')
    parser.add_argument('--processes', type=int, default=None,
                        help='worker processes (default: one per core)')
    parser.add_argument('--output', metavar='DIR', default=None,
                        help='output directory (default runs/sweep_<timestamp>)')
    parser.set_defaults(func=run)
    return parser


def _progress(done, total):
    if sys.stderr.isatty():
        print(f'\rsweep: {done}/{total} points ({100.0 * done / total:5.1f} %)', end='',
              file=sys.stderr, flush=True)
    elif done == total or done * 4 // total != (done - 1) * 4 // total:
        print(f'sweep: {done}/{total} points ({100.0 * done / total:5.1f} %)',
              file=sys.stderr, flush=True)


def run(args):
    """Run the subcommand; return the exit code."""
    try:
        sets = list(args.sets)
        if not any(text.partition('=')[0].strip() == 'impedance.mass' for text in sets):
            sets.insert(0, 'impedance.mass=0.06')
        values = resolve_parameters(DESIGN_SPECS, params_file=args.params_file,
                                    node_names=(NODE_NAME,), sets=sets)
        settings = ControllerSettings.from_values(values)
        beam = BeamParameters.from_values(values)
        n_plant = values['plant.modes']
        if n_plant < settings.design_modes:
            raise ParameterError(f'plant.modes = {n_plant} refused: must be >= design.modes '
                                 f'= {settings.design_modes}')
        stiffnesses = args.contact_stiffness
        if stiffnesses is None:
            stiffnesses = list(DEFAULT_STIFFNESSES)
        for k in stiffnesses:
            if not (math.isfinite(k) and k >= 0.0):
                raise ParameterError(f'--contact-stiffness {k!r} refused: expected a finite '
                                     f'float >= 0 [N/m]')
        ranges = None
        if args.ranges is not None:
            if len(args.ranges) == 2:
                ranges = (tuple(args.ranges), tuple(args.ranges))
            elif len(args.ranges) == 4:
                ranges = (tuple(args.ranges[:2]), tuple(args.ranges[2:]))
            else:
                raise ParameterError(f'--range expects 2 or 4 numbers, found '
                                     f'{len(args.ranges)}')
        if args.processes is not None and args.processes < 1:
            raise ParameterError(f'--processes must be >= 1, found {args.processes}')
        output = Path(args.output) if args.output else \
            Path('runs') / time.strftime('sweep_%Y%m%d_%H%M%S')
        start = time.perf_counter()
        result = run_sweep(beam, settings, n_plant, stiffnesses, axes=args.axes,
                           points=args.points, ranges=ranges, processes=args.processes,
                           progress=_progress)
    except (ParameterError, DesignError, TypeError, ValueError) as error:
        print(f'sweep: {error}', file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    print('', file=sys.stderr)
    os.makedirs(output, exist_ok=True)
    write_csv(result, output / 'stability_map.csv')
    marks = []
    if args.axes == 'poles':
        # The paper's contact and free impedance sets, as pole pairs.
        for label, (C, K) in (('paper contact', (1.8, 12.5)), ('paper free', (2.1, 16.0))):
            M = result.mass
            disc = C * C - 4.0 * M * K
            if disc >= 0.0:
                root = math.sqrt(disc)
                marks.append(((-C - root) / (2 * M), (-C + root) / (2 * M), label))
    else:
        marks = [(12.5, 1.8, 'paper contact'), (16.0, 2.1, 'paper free')]
    write_png(result, output / 'stability_map.png', marks)
    M, C, K = impedance_of(args.axes, float(result.first[0]), float(result.second[0]),
                           result.mass)
    print(f'{result.n_points} grid points ({result.first.size} x {result.second.size} '
          f'impedances x {len(result.stiffnesses)} wall stiffnesses) in {elapsed:.2f} s '
          f'({result.n_points / elapsed:.0f} points/s); {len(result.refused)} designs refused')
    for line in boundary_summary(result):
        print(line)
    print(f'wrote {output / "stability_map.csv"} and {output / "stability_map.png"}')
    return 0

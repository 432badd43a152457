"""``sweep`` subcommand: stability map of the sampled closed loop over impedance and wall.

For each grid point of the target impedance (its two real poles p1, p2 with M fixed, or K and
C) the sliding surface is designed and the sampled closed loop's spectral radius at
``control.period`` is taken in free motion and against each wall stiffness; for a
``controller.law`` that gives its linear form (``--set controller.law=collocated_pd``) the
loop of that form instead. Writes
``stability_map.csv`` (one row per grid point) and ``stability_map.png`` (one panel per wall
stiffness) into ``--output`` (default ``runs/sweep_<timestamp>``); progress on stderr.
Parameters are resolved as for ``design``: defaults, ``--params-file``, ``--set``. Exit codes:
0 written, 2 bad input.

With ``--simulate SCENARIO`` it runs the whole scenario instead, once per point of a grid over
any plant or controller parameters (``--axis NAME=LOW:HIGH[:log]``, repeatable; ``--points``
split evenly over the axes), each point what ``flexlink batch SCENARIO --duration D --set
NAME=VALUE ...`` gives, on ``--workers`` local processes or on the Dask cluster at
``--scheduler``. Writes into ``--output`` (default ``runs/simsweep_<timestamp>``; a folder
holding the same sweep is resumed, also with ``--resume FOLDER``) ``sweep.json``,
``points.jsonl`` (as points finish), ``points.csv`` and ``maps.png``; ``--json`` prints the
points. Exit codes: 0 written, 1 a chunk failed on the cluster repeatedly or a local worker
process ended (killed) before its chunk was done, 2 bad input, 130
interrupted (finished points kept in both cases).
"""

import argparse
import json
import os
from pathlib import Path
import sys
import time

from flexlink_impedance_controller.cli.design import add_parameter_options
from flexlink_impedance_controller.experiments.defaults import (
    AXES, DEFAULT_AXES, DEFAULT_POINTS, DEFAULT_RANGES, DEFAULT_STIFFNESSES, ImpedanceAxes)

# The design, the map and the sweep are imported by the functions that run them, not here:
# building the flexlink parser (register) imports this module, and needs only the defaults.

__all__ = ['register', 'sweep_command', 'MAX_POINTS']

#: Most grid points of one sweep: a bound on memory and time before anything runs.
MAX_POINTS = 1_000_000


def _points(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected an integer, found {text!r}') from None
    if not 1 <= value <= MAX_POINTS:
        raise argparse.ArgumentTypeError(f'must be in [1, {MAX_POINTS}], found {value}')
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` subcommand to an argparse subparsers object."""
    parser = subparsers.add_parser(
        'sweep', help='stability map over target impedance and wall stiffness',
        description=__doc__)
    add_parameter_options(parser, '; impedance.mass is the fixed M (default the contact set, '
                          '0.06 kg)')
    parser.add_argument('--contact-stiffness', metavar='K', action='append', type=float,
                        default=None, dest='contact_stiffness',
                        help='wall stiffness k_e [N/m] of one panel (repeatable; default '
                        + ', '.join(f'{k:g}' for k in DEFAULT_STIFFNESSES) + '; 0 is free '
                        'motion)')
    parser.add_argument('--axes', choices=AXES, default='poles',
                        help="'poles': the two real impedance poles p1, p2 [rad/s]; 'kc': "
                        'K [N/m] and C [N s/m] (default poles)')
    parser.add_argument('--points', type=_points, default=None,
                        help=f'grid points in total over all panels, 1 to {MAX_POINTS} '
                        f'(default {DEFAULT_POINTS}; with --simulate 400)')
    parser.add_argument('--range', type=float, nargs='+', metavar='VALUE', default=None,
                        dest='ranges', help='LOW HIGH (both axes) or LOW1 HIGH1 LOW2 HIGH2; '
                        f'default poles {DEFAULT_RANGES["poles"][0]}, kc K '
                        f'{DEFAULT_RANGES["kc"][0]} C {DEFAULT_RANGES["kc"][1]}')
    parser.add_argument('--processes', type=int, default=None,
                        help='worker processes (default: one per core)')
    parser.add_argument('--output', metavar='DIR', default=None,
                        help='output directory (default runs/sweep_<timestamp>, with '
                        '--simulate runs/simsweep_<timestamp>)')
    simulate = parser.add_argument_group('full-scenario sweep (--simulate)')
    simulate.add_argument('--simulate', metavar='SCENARIO', default=None,
                          help='run this scenario at every grid point instead of the linear map')
    simulate.add_argument('--axis', metavar='NAME=LOW:HIGH[:log]', action='append',
                          default=[], dest='axes_list',
                          help='a swept plant or controller parameter (repeatable; default '
                          + ' '.join(DEFAULT_AXES) + ')')
    simulate.add_argument('--duration', type=float, default=None,
                          help='simulated seconds per point (default: the scenario duration)')
    simulate.add_argument('--workers', type=int, default=None,
                          help='local worker processes (default: one per core)')
    simulate.add_argument('--scheduler', metavar='ADDRESS', default=None,
                          help='Dask scheduler address (tcp://host:port): run the points there')
    simulate.add_argument('--resume', metavar='FOLDER', default=None,
                          help='complete the sweep in FOLDER (same as --output FOLDER)')
    simulate.add_argument('--json', action='store_true',
                          help='print the points as JSON ({"points": [...]})')
    parser.set_defaults(func=sweep_command)


def _progress(done, total):
    if sys.stderr.isatty():
        print(f'\rsweep: {done}/{total} points ({100.0 * done / total:5.1f} %)', end='',
              file=sys.stderr, flush=True)
    elif done == total or done * 4 // total != (done - 1) * 4 // total:
        print(f'sweep: {done}/{total} points ({100.0 * done / total:5.1f} %)',
              file=sys.stderr, flush=True)


def sweep_command(args: argparse.Namespace) -> int:
    """``flexlink sweep`` (the linear map, or ``--simulate``); return the exit code."""
    if getattr(args, 'simulate', None) is not None or getattr(args, 'resume', None):
        return _simulate(args)
    from flexlink_msgs_py.params import ParameterError
    from flexlink_impedance_controller.analysis.claims import (
        PAPER_CONTACT_IMPEDANCE, PAPER_FREE_IMPEDANCE)
    from flexlink_impedance_controller.cli.design import check_wall_stiffness, resolve_design
    from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW, load_law
    from flexlink_impedance_controller.design.errors import DesignError
    from flexlink_impedance_controller.design.settings import check_plant_modes
    from flexlink_impedance_controller.design.surface import impedance_roots
    from flexlink_impedance_controller.experiments.law_stability_map import gives_linear_form
    from flexlink_impedance_controller.experiments.stability_map import (
        boundary_summary, impedance_of, run_sweep, write_csv, write_png)
    from flexlink_impedance_controller.runs.folder import check_output

    try:
        sets = list(args.sets)
        if not any(text.partition('=')[0].strip() == 'impedance.mass' for text in sets):
            sets.insert(0, 'impedance.mass=0.06')
        values, settings, beam = resolve_design(args.params_file, sets)
        law_values = None
        if settings.controller_law != DEFAULT_LAW:
            if not gives_linear_form(load_law(settings.controller_law)):
                raise ParameterError(f'controller.law = {settings.controller_law!r} refused: '
                                     'the stability map needs the linear form of the law '
                                     '(ControlLaw.linear_form), and this law gives none; '
                                     'use sweep --simulate with the law in the scenario file')
            law_values = values
        n_plant = values['plant.modes']
        check_plant_modes(n_plant, settings.design_modes)
        stiffnesses = args.contact_stiffness
        if stiffnesses is None:
            stiffnesses = list(DEFAULT_STIFFNESSES)
        for k in stiffnesses:
            check_wall_stiffness(k)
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
        check_output(str(output), True)  # a new or empty folder: nothing overwritten
        start = time.perf_counter()
        result = run_sweep(beam, settings, n_plant, stiffnesses, axes=args.axes,
                           points=DEFAULT_POINTS if args.points is None else args.points,
                           ranges=ranges, processes=args.processes,
                           progress=_progress, law_values=law_values)
    except (ParameterError, DesignError, TypeError, ValueError) as error:
        print(f'sweep: {error}', file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    print('', file=sys.stderr)
    os.makedirs(output, exist_ok=True)
    write_csv(result, output / 'stability_map.csv')
    marks = []
    if args.axes == ImpedanceAxes.POLES:
        # The paper's contact and free impedance sets, as pole pairs.
        for label, (C, K) in (('paper contact', PAPER_CONTACT_IMPEDANCE),
                              ('paper free', PAPER_FREE_IMPEDANCE)):
            first, second = impedance_roots(result.mass, C, K)
            if not isinstance(first, complex):
                marks.append((first, second, label))
    else:
        marks = [(K, C, label) for label, (C, K) in (('paper contact', PAPER_CONTACT_IMPEDANCE),
                                                     ('paper free', PAPER_FREE_IMPEDANCE))]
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


def _format_duration(seconds):
    seconds = int(round(seconds))
    return f'{seconds // 60}m{seconds % 60:02d}s' if seconds >= 60 else f'{seconds}s'


class _Progress:
    """Points done, rate and estimated time left, on stderr."""

    def __init__(self, total):
        self.total = total
        self._shown = -1

    def __call__(self, done, missing, elapsed):
        left = elapsed / done * (missing - done) if done else 0.0
        count = self.total - missing + done  # the points there before, and these
        fraction = count / self.total if self.total else 1.0
        bar = '#' * int(30 * fraction)
        text = (f'sweep: [{bar:<30}] {count}/{self.total} points, '
                f'{done / max(elapsed, 1e-9):.1f} points/s, {_format_duration(left)} left')
        if sys.stderr.isatty():
            print('\r' + text, end='', file=sys.stderr, flush=True)
        elif int(10 * fraction) != self._shown or done == missing:
            self._shown = int(10 * fraction)
            print(text, file=sys.stderr, flush=True)


def _simulate(args):
    """``sweep --simulate``: full scenario runs over a parameter grid; return the exit code."""
    from flexlink_msgs_py.params import ParameterError
    from flexlink_impedance_controller.design.errors import DesignError
    from flexlink_impedance_controller.experiments.simulated_sweep import (
        check_sweep_output, grid_points, parse_axis, PointStatus, read_definition,
        read_results, run_simsweep, SimSweep, SPEC_FILE, SweepFileError)
    from flexlink_impedance_controller.experiments.simulated_sweep_maps import (
        linear_boundary, write_maps, write_points_csv)
    from flexlink_impedance_controller.runs.parameters import run_law
    from flexlink_impedance_controller.scenario.schema import load_scenario, ScenarioError

    try:
        output = args.resume or args.output
        scenario_path = args.simulate
        if output is not None:
            check_sweep_output(output)
        if args.resume and scenario_path is None:
            spec = read_definition(args.resume)
            scenario_path = spec['scenario']
            axes_texts = args.axes_list or spec['axes']
            points = args.points if args.points is not None else spec['points']
            duration = args.duration if args.duration is not None else spec['duration_s']
            params_file = args.params_file or spec['params_file']
        else:
            axes_texts = args.axes_list or list(DEFAULT_AXES)
            points = args.points if args.points is not None else 400
            duration, params_file = args.duration, args.params_file
        if args.resume and args.output and Path(args.output) != Path(args.resume):
            raise ParameterError(f'--resume {args.resume} and --output {args.output} differ')
        if args.sets:
            raise ParameterError('--set is not used with --simulate: sweep it with --axis '
                                 'or put it in the scenario')
        if args.workers is not None and args.workers < 1:
            raise ParameterError(f'--workers must be >= 1, found {args.workers}')
        scenario = load_scenario(scenario_path)
        own = run_law(scenario, (), params_file)[1]  # the law's own parameters: axes too
        try:
            axes = [parse_axis(text, own) for text in axes_texts]
        except ParameterError as error:
            if args.axes_list:
                raise
            raise SweepFileError(f'{Path(args.resume) / SPEC_FILE}: axes: {error}') from None
        sweep = SimSweep(scenario, axes, points, duration, params_file)
        if output is None:
            output = Path('runs') / time.strftime('simsweep_%Y%m%d_%H%M%S')
        output = Path(output)
        total = sweep.to_dict()['grid_points']
        start = time.perf_counter()
        computed, total = run_simsweep(
            sweep, output, workers=args.workers, scheduler=args.scheduler,
            progress=_Progress(total),
            notice=lambda text: print(f'sweep: {text}', file=sys.stderr, flush=True))
    except (ParameterError, DesignError, ScenarioError, TypeError, ValueError, OSError) as error:
        print(f'sweep: {" ".join(str(error).split())}', file=sys.stderr)
        return 2
    except RuntimeError as error:  # a chunk failed on the cluster too often, a worker was lost
        print(f'sweep: {" ".join(str(error).split())}; finished points kept in {output}',
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'\nsweep: interrupted; finished points kept in {output}; run the same command '
              f'again (or --resume {output}) to complete it', file=sys.stderr)
        return 130
    elapsed = time.perf_counter() - start
    if sys.stderr.isatty():
        print('', file=sys.stderr)
    records = read_results(output, grid_points(sweep.axes, sweep.points))
    write_points_csv(sweep, records, output / 'points.csv')
    write_maps(sweep, records, output / 'maps.png', linear_boundary(sweep, records))
    refused = sum(1 for r in records.values() if r.get('status') != PointStatus.OK)
    stable = sum(1 for r in records.values() if r.get('stable'))
    if args.json:
        stream = sys.stdout
        stream.write('{"sweep": ' + json.dumps(sweep.to_dict()) + ', "points": [')
        for n, index in enumerate(sorted(records)):
            stream.write((',\n' if n else '\n') + json.dumps(records[index]))
        stream.write('\n]}\n')
    else:
        print(f'{computed} of {total} points computed in {elapsed:.1f} s '
              f'({total - computed} already there); {stable} stable, {refused} refused')
        print(f'wrote {output / "points.jsonl"}, {output / "points.csv"} and '
              f'{output / "maps.png"}')
    return 0

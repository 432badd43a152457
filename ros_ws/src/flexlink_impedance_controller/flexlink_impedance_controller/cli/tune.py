"""``tune`` subcommand: vibration poles that stop the bouncing, robust to the plant.

Searches ``vibration.poles`` (one pair per design mode, the same list for the free and the
contact gains) for the largest worst-case decay margin sigma = -ln(rho)/T_c of the sampled
closed loop over every gain set of the scenarios, free motion and the walls of
``validation.contact_stiffness`` plus ``--wall`` (10,000 N/m by default), and every corner
of the plant uncertainty (``--vary``, tip mass and EI +/- 10 % by default), subject to
``--max-impedance-error`` on the realised impedance over (0, omega_0]. Then confirms the
trade-off front (impedance error against margin) with batch runs of each scenario, nominal and
with the plant alone perturbed to its softest corner. Progress on stderr. Exit codes: 0 a
design within the bound is stable in every checked loop, 1 none found, 2 bad input.
"""

import argparse
from datetime import datetime
import json
import math
import os
from pathlib import Path
import sys
import time
from typing import Sequence

from flexlink_msgs_py.errors import OutputError

from flexlink_impedance_controller.experiments.defaults import (
    DEFAULT_MAX_IMPEDANCE_ERROR, DEFAULT_VARY, EXTRA_WALLS)
from flexlink_impedance_controller.runs.progress import time_left_text

# The design, the margins, the tuners and the batch runs are imported by the functions that use
# them, not here: building the flexlink parser (register) imports this module, and needs only
# the defaults.

__all__ = ['register', 'tune_command', 'output_path', 'RUNS']

#: Where ``--output`` puts a bare file name (as ``flexlink run`` its run folders).
RUNS = Path('runs')

#: Short names accepted by ``--vary``.
VARY_ALIASES = {'EI': 'beam.youngs_modulus', 'ei': 'beam.youngs_modulus',
                'tip_mass': 'beam.tip_mass'}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``tune`` subcommand to an argparse subparsers object."""
    parser = subparsers.add_parser(
        'tune', help='choose vibration poles for a robust worst-case margin',
        description=__doc__)
    parser.add_argument('scenarios', nargs='+', metavar='SCENARIO',
                        help='scenario YAML file(s), tuned together')
    parser.add_argument('--set', metavar='NAME=VALUE', action='append', default=[],
                        dest='sets', help='override a plant or controller parameter, as for '
                        'batch (repeatable)')
    parser.add_argument('--vary', metavar='NAME=FRACTION', action='append', default=None,
                        help='plant parameter varied by +/- FRACTION in the corners (beam.*, '
                        'EI = beam.youngs_modulus; repeatable; default beam.tip_mass=0.1, '
                        'beam.youngs_modulus=0.1)')
    parser.add_argument('--wall', metavar='K', action='append', type=float, default=None,
                        help='wall stiffness [N/m] checked besides validation.contact_stiffness '
                        '(repeatable; default ' + ', '.join(f'{k:g}' for k in EXTRA_WALLS) + ')')
    parser.add_argument('--max-impedance-error', type=float,
                        default=DEFAULT_MAX_IMPEDANCE_ERROR, metavar='E',
                        help='bound on the largest relative impedance error over (0, omega_0] '
                        f'(default {DEFAULT_MAX_IMPEDANCE_ERROR:g})')
    parser.add_argument('--starts', type=int, default=4,
                        help='start points per searched bound (default 4)')
    parser.add_argument('--budget', type=int, default=250,
                        help='evaluations per search (default 250)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the start points')
    parser.add_argument('--workers', type=int, default=None,
                        help='worker processes (default: one per core)')
    parser.add_argument('--duration', type=float, default=40.0, metavar='S',
                        help='simulated duration of the confirming batch runs (default 40)')
    parser.add_argument('--no-confirm', action='store_true', help='skip the batch runs')
    parser.add_argument('--max-command', type=float, default=250.0, metavar='U',
                        help='|u| [rad/s^2] a confirmed run should stay below (default 250)')
    parser.add_argument('--json', action='store_true', help='print the result as JSON')
    parser.add_argument('--output', metavar='FILE', nargs='?', const='', default=None,
                        help='write the best design as a ROS parameter file: a bare file name '
                        'goes into runs/, a path with a folder is taken as given, no FILE is '
                        'runs/<timestamp>_<scenario>_tuned.yaml')
    parser.set_defaults(func=tune_command)


def _parse_vary(texts: Sequence) -> tuple:
    """``NAME=FRACTION`` texts -> ((name, fraction), ...) with aliases resolved."""
    from flexlink_msgs_py.params import ParameterError

    result = []
    for text in texts:
        name, sep, value = text.partition('=')
        name = name.strip()
        if not sep:
            raise ParameterError(f'--vary {text!r}: expected NAME=FRACTION')
        name = VARY_ALIASES.get(name, name)
        if not name.startswith('beam.'):
            name = 'beam.' + name
        try:
            fraction = float(value)
        except ValueError:
            raise ParameterError(f'--vary {text!r}: expected a number in (0, 1) after =, '
                                 f'found {value!r}') from None
        result.append((name, fraction))
    return tuple(result)


class _SearchProgress:
    """``progress(done, total, best)`` of :func:`tune.tune`: a line per finished search, with
    the time left at the rate so far."""

    def __init__(self):
        self.started = time.monotonic()

    def __call__(self, done, total, best):
        left = time_left_text(done, total, time.monotonic() - self.started)
        text = f'tune: search {done}/{total}, best margin {best:.4g} 1/s, {left}'
        end = '\x1b[K\r' if sys.stderr.isatty() and done < total else '\n'
        print(text, end=end, file=sys.stderr, flush=True)


def _poles_text(poles):
    pairs = [(poles[i], abs(poles[i + 1])) for i in range(0, len(poles), 2)]
    return ', '.join(f'{re:.4g}{"" if im == 0 else f"+/-{im:.4g}j"}' for re, im in pairs)


def _row(label, evaluation):
    return (f'{label:<22} {_poles_text(evaluation.poles):<36} '
            f'{evaluation.margin_per_s:>9.4g} {evaluation.spectral_radius:>11.8f} '
            f'{evaluation.impedance_error_max:>9.4g} {evaluation.impedance_error_frequency:>8.4g}'
            f' {evaluation.impedance_error_median:>8.3g}')


def _number(value, spec):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    return format(value, spec)


def _run_text(runs, max_command):
    nominal = runs.get('nominal', {})
    other = runs.get('plant_only', {})
    if 'separations' not in nominal:
        return f'failed: {nominal.get("reason", "?")}'
    command_ok = (nominal['max_abs_command'] or math.inf) <= max_command
    return (f'{nominal["separations"]:>3}/{_number(other.get("separations"), ">3")}'
            f'  {_number(nominal["q1_decay_rate_per_s"], ">6.3f")}'
            f'/{_number(other.get("q1_decay_rate_per_s"), "<6.3f")}'
            f' {_number(nominal["peak_force_n"], ">7.4f")}'
            f' {_number(nominal["max_abs_command"], ">7.1f")}{" " if command_ok else "!"}'
            f' {_number(nominal["final_force_n"], ">9.6f")}'
            f' {_number(nominal["predicted_force_n"], ">9.6f")}'
            f' {_number(nominal["force_relative_error"], ">9.2e")}')


def _text(result, confirmations, labels, plant_only_label, args, timing):
    problem = result.problem
    lines = [f'tune: {problem.name}: gain sets ' + ', '.join(g for g, _ in problem.gain_sets)
             + '; walls free, ' + ', '.join(f'{k:g}' for k in problem.walls) + ' N/m; '
             f'{len(problem.corners)} plant variants ({", ".join(c for c, _ in problem.corners)})'
             f'; {len(result.best.checked)} loops per candidate',
             f'searched {result.evaluations} candidates ({len(result.bounds)} bounds x '
             f'{args.starts} starts x <= {args.budget}) in {timing[0]:.1f} s, seed '
             f'{args.seed}; confirmation runs {timing[1]:.1f} s',
             '',
             f'{"design":<22} {"vibration poles [rad/s]":<36} {"margin":>9} {"rho":>11} '
             f'{"imp.err":>9} {"at rad/s":>8} {"median":>8}',
             _row('paper rule', result.paper),
             _row(f'best (err <= {problem.max_impedance_error:g})', result.best),
             'trade-off front (impedance error against margin):']
    for i, evaluation in enumerate(result.front):
        lines.append(_row(f'  front {i + 1}', evaluation))
    worst = sorted(result.best.checked, key=lambda c: -c['spectral_radius'])[:3]
    lines.append('best: tightest loops: ' + '; '.join(
        f'{c["gains"]}, k_e {c["contact_stiffness"]:g}, {c["corner"]}: rho '
        f'{c["spectral_radius"]:.8f}' for c in worst))
    if confirmations:
        lines += ['', f'confirmation: batch runs of {args.duration:g} s, nominal / plant only '
                  f'perturbed ({plant_only_label}); ! marks max |u| > {args.max_command:g}',
                  f'{"design":<14} {"scenario":<12} {"sep":>7}  {"q1 decay 1/s":<13} '
                  f'{"peak f":>7} {"max|u|":>7}  {"final f":>9} {"eq.69-71":>9} {"rel.err":>9}']
        for label, confirmation in zip(labels, confirmations):
            for scenario, runs in confirmation.items():
                lines.append(f'{label:<14} {scenario:<12} {_run_text(runs, args.max_command)}')
    return '\n'.join(lines)


def output_path(text: str, scenario_names: Sequence) -> Path:
    """The parameter file ``--output TEXT`` names.

    Parameters
    ----------
    text : str
        The argument of ``--output``: ``''`` (the option without a file) for
        ``runs/<timestamp>_<scenarios>_tuned.yaml``; a bare file name (no folder part, as
        ``tuned.yaml``) for ``runs/<name>``; anything else (``./tuned.yaml``,
        ``out/tuned.yaml``, an absolute path) as given.
    scenario_names : sequence of str
        The tuned scenarios, for the default name.

    Returns
    -------
    Path
    """
    if not text:
        stem = '+'.join(scenario_names) or 'tune'
        return RUNS / f'{datetime.now():%Y%m%d-%H%M%S}_{stem}_tuned.yaml'
    if os.sep not in text and (os.altsep is None or os.altsep not in text):
        return RUNS / text
    return Path(text)


def _check_output(output):
    """Refuse an ``--output`` that cannot take the parameter file, before the search."""
    if output is None:
        return
    path = Path(output)
    if path.is_dir():
        raise OutputError(f'--output {path}: is a folder; give the parameter file to write')
    if path.exists():
        raise OutputError(f'--output {path}: exists; tune never overwrites a file (give a new '
                          'name)')
    parent = path.parent if str(path.parent) else Path('.')
    if parent == RUNS and not parent.exists():
        try:
            parent.mkdir()
        except OSError as error:
            raise OutputError(f'--output {path}: cannot create {parent} '
                              f'({error.strerror})') from None
    if not parent.is_dir():
        raise OutputError(f'--output {path}: the folder {parent} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f'--output {path}: cannot write in {parent} (permission denied)')


def _check_arguments(args, scenarios):
    """Every number of the command line and the output, before minutes of search."""
    from flexlink_msgs_py.params import ParameterError
    from flexlink_impedance_controller.cli.design import check_wall_stiffness
    from flexlink_impedance_controller.runs.parameters import resolve_run

    for option, value in (('--max-impedance-error', args.max_impedance_error),
                          ('--max-command', args.max_command)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f'{option} {value!r} refused: must be a finite number > 0')
    for k in args.wall or ():
        check_wall_stiffness(k, '--wall', positive=True)
    if args.workers is not None and args.workers < 1:
        raise ParameterError(f'--workers {args.workers} refused: must be >= 1')
    if not args.no_confirm:
        for scenario in scenarios:  # the confirming runs: the duration a batch run accepts
            resolve_run(scenario, args.sets, duration=args.duration, check_design=False,
                        with_text=False)
    _check_output(args.output)


def _accepted_file(problem, best, ok):
    """Why the best design would not make a parameter file the controller accepts, or ''."""
    from flexlink_impedance_controller.control.core import design_for_values
    from flexlink_impedance_controller.design.errors import DesignError

    if not ok:
        return (f'no design within the bound (--max-impedance-error '
                f'{problem.max_impedance_error:g}) is stable in every checked loop')
    try:
        design_for_values(dict(problem.base_values, **{'vibration.poles': list(best.poles)}))
    except (DesignError, ValueError) as error:
        return f'the controller refuses the best design: {error}'
    return ''


def tune_command(args: argparse.Namespace) -> int:
    """``flexlink tune``; return the exit code."""
    from flexlink_msgs_py.params import ParameterError
    from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW, load_law
    from flexlink_impedance_controller.design.errors import DesignError
    from flexlink_impedance_controller.experiments.law_tuner import tunable_ranges
    from flexlink_impedance_controller.experiments.margins import problem_for_scenarios
    from flexlink_impedance_controller.experiments.tuner import (
        evaluation_to_dict, tune, write_params_file)
    from flexlink_impedance_controller.experiments.tuner_confirm import (
        confirm_all, softest_corner)
    from flexlink_impedance_controller.scenario.schema import load_scenario, ScenarioError

    try:
        scenarios = [load_scenario(path) for path in args.scenarios]
        if args.output is not None:
            args.output = output_path(args.output, [sc.name for sc in scenarios])
        vary = DEFAULT_VARY if args.vary is None else _parse_vary(args.vary)
        walls = EXTRA_WALLS if args.wall is None else tuple(args.wall)
        _check_arguments(args, scenarios)
        problem = problem_for_scenarios(scenarios, vary=vary, extra_walls=walls,
                                        max_impedance_error=args.max_impedance_error,
                                        sets=args.sets)
        law = problem.base_values.get('controller.law', DEFAULT_LAW)
        if law != DEFAULT_LAW:  # what the law declares to tune (refused when nothing)
            tunable_ranges(load_law(law), f'controller.law = {law!r}')
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise ValueError(f'--duration must be finite and > 0, found {args.duration!r}')
        workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    except (ScenarioError, ParameterError, DesignError, TypeError, ValueError) as error:
        print(f'tune: {error}', file=sys.stderr)
        return 2
    if law != DEFAULT_LAW:
        return _tune_law(args, scenarios, problem)
    start = time.monotonic()
    try:
        result = tune(problem, n_starts=args.starts, budget=args.budget, seed=args.seed,
                      workers=workers, progress=_SearchProgress())
    except (TypeError, ValueError) as error:
        print(f'tune: {error}', file=sys.stderr)
        return 2
    candidates, labels = [], []
    plant_label, plant_changes = softest_corner(problem)
    confirmations = []
    search_s = time.monotonic() - start
    if not args.no_confirm:
        candidates = [None] + [e.poles for e in result.front]
        labels = ['paper rule']
        for i, evaluation in enumerate(result.front):
            mark = ' best' if evaluation.poles == result.best.poles else ''
            labels.append(f'front {i + 1}{mark}')
        if result.best.poles not in candidates:
            candidates.append(result.best.poles)
            labels.append('best')
        print(f'tune: confirming {len(candidates)} designs on {len(scenarios)} scenario(s) '
              f'({args.duration:g} s batch runs)', file=sys.stderr, flush=True)
        confirmations = confirm_all(scenarios, candidates, duration=args.duration,
                                    plant_only=plant_changes or None, workers=workers)
    wall_s = time.monotonic() - start
    timing = (search_s, wall_s - search_s)
    ok = result.best.feasible and result.best.impedance_error_max <= problem.max_impedance_error
    refusal = _accepted_file(problem, result.best, ok) if args.output else ''
    if args.json:
        data = evaluation_to_dict(result.best)
        data.update({
            'scenarios': [sc.name for sc in scenarios],
            'gain_sets': [label for label, _ in problem.gain_sets],
            'walls': list(problem.walls),
            'corners': [{'label': label, 'changes': changes}
                        for label, changes in problem.corners],
            'max_impedance_error': problem.max_impedance_error,
            'bounds': list(result.bounds), 'evaluations': result.evaluations,
            'seed': args.seed, 'wall_time_s': wall_s, 'search_time_s': timing[0],
            'confirmation_time_s': timing[1],
            'paper': evaluation_to_dict(result.paper),
            'front': [evaluation_to_dict(e, with_checked=False) for e in result.front],
            'plant_only': {'label': plant_label, 'changes': plant_changes},
            'confirmation': [{'design': label, 'vibration_poles': None if poles is None
                              else list(poles), 'runs': runs}
                             for label, poles, runs in zip(labels, candidates, confirmations)],
        })
        print(json.dumps(data, indent=2, allow_nan=False,
                         default=lambda v: None))
    else:
        print(_text(result, confirmations, labels, plant_label, args, timing), flush=True)
    # The results are out before the file is written: a failed write loses none of them.
    if args.output and refusal:
        print(f'tune: no parameter file written: {refusal}', file=sys.stderr)
    elif args.output:
        write_params_file(args.output, problem, result.best)
        print(f'parameter file: {args.output}', file=sys.stderr if args.json else sys.stdout)
    return 0 if ok else 1


def _law_row(label, evaluation):
    values = ', '.join(f'{name} = {value:.6g}' for name, value in evaluation.values.items())
    if evaluation.refused:
        return f'{label:<16} {values}: refused ({evaluation.refused})'
    return (f'{label:<16} {values}: margin {evaluation.margin_per_s:.4g} 1/s, rho '
            f'{evaluation.spectral_radius:.8f}')


def _tune_law(args, scenarios, problem):
    """``flexlink tune`` for a law other than the sliding-mode law (:mod:`.law_tuner`)."""
    from flexlink_msgs_py.params import ParameterError
    from flexlink_impedance_controller.experiments.law_tuner import (
        confirm_law, evaluation_dict, law_params_document, tune_law)

    start = time.monotonic()
    try:
        result = tune_law(problem, n_starts=args.starts, budget=args.budget, seed=args.seed)
    except (ParameterError, TypeError, ValueError) as error:
        print(f'tune: {error}', file=sys.stderr)
        return 2
    search_s = time.monotonic() - start
    best = result.best
    confirmations = [] if args.no_confirm else confirm_law(scenarios, best.values, args.sets,
                                                           args.duration)
    law = problem.base_values['controller.law']
    if args.json:
        data = evaluation_dict(best)
        data.update({'law': law, 'scenarios': [sc.name for sc in scenarios],
                     'tunable': {n: list(r) for n, r in result.ranges.items()},
                     'gain_sets': [label for label, _ in problem.gain_sets],
                     'walls': list(problem.walls),
                     'corners': [label for label, _ in problem.corners],
                     'evaluations': result.evaluations, 'seed': args.seed,
                     'search_time_s': search_s,
                     'scenario_values': evaluation_dict(result.start, with_checked=False),
                     'confirmation': confirmations})
        print(json.dumps(data, indent=2, allow_nan=False, default=lambda v: None))
    else:
        ranges = ', '.join(f'{n} in [{lo:g}, {hi:g}]' for n, (lo, hi) in result.ranges.items())
        lines = [f'tune: {problem.name}: controller.law = {law}: {ranges}; gain sets '
                 + ', '.join(g for g, _ in problem.gain_sets) + '; walls free, '
                 + ', '.join(f'{k:g}' for k in problem.walls) + f' N/m; {len(problem.corners)} '
                 f'plant variants; {result.evaluations} candidates in {search_s:.1f} s, seed '
                 f'{args.seed}',
                 _law_row('scenario values', result.start), _law_row('best', best)]
        if best.checked:
            worst = sorted(best.checked, key=lambda c: -c['spectral_radius'])[:3]
            lines.append('best: tightest loops: ' + '; '.join(
                f'{c["gains"]}, k_e {c["contact_stiffness"]:g}, {c["corner"]}: rho '
                f'{c["spectral_radius"]:.8f}' for c in worst))
        for run in confirmations:
            lines.append(f'confirmation ({args.duration:g} s batch run) {run["scenario"]}: exit '
                         f'{run["exit_code"]}, {run["reason"]}'
                         + (f', max |u| {run["max_abs_command"]:.4g} rad/s^2, final force '
                            f'{run["final_force_n"]:.6g} N' if 'final_force_n' in run else ''))
        print('\n'.join(lines), flush=True)
    if args.output and not best.stable:
        print('tune: no parameter file written: no tuned values are stable in every checked '
              'loop', file=sys.stderr)
    elif args.output:
        import yaml
        from pathlib import Path

        path = Path(args.output)
        tmp = path.with_name(f'.{path.name}.tmp')
        header = (f'# flexlink tune: {", ".join(best.values)} for {problem.name} '
                  f'(controller.law = {law})\n# worst-case margin {best.margin_per_s:.4g} 1/s '
                  f'(spectral radius {best.spectral_radius:.8f}) over {len(best.checked)} '
                  'loops\n')
        try:
            tmp.write_text(header + yaml.safe_dump(law_params_document(problem, best.values),
                                                   sort_keys=False))
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        print(f'parameter file: {args.output}', file=sys.stderr if args.json else sys.stdout)
    return 0 if best.stable else 1

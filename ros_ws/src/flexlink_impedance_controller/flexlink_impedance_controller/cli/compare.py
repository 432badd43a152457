"""``flexlink compare SCENARIO --law A --law B ...``: several control laws on one scenario.

Each law runs the scenario as ``flexlink batch --set controller.law=NAME`` runs it (the same
parameter route and engine choice); one report folder holds the overlay figure, the table
(``compare.csv``, ``report.md``) and the verdicts (:mod:`.compare`). Every law is loaded and
its parameters resolved before anything runs; bad input (an unknown law, one that fails to
load, fewer than two, a duplicate, a refused design) is one line and exit 2. Exit codes: 0
every law ran to the scenario's end, 1 one did not (the plant stopped, a switch was
refused), 2 bad input.
"""

import argparse
import math
from pathlib import Path
import sys

from flexlink_impedance_controller.runs.engines import Engine

# The experiment's modules are imported by compare_command, not here: building the flexlink
# parser (register) imports this module, and needs none of them.

__all__ = ['register', 'compare_command']


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``compare`` to an argparse subparsers object."""
    parser = subparsers.add_parser('compare', help='run several control laws on one scenario '
                                   'and write one report', description=__doc__)
    parser.add_argument('scenario', metavar='SCENARIO', help='scenario YAML file')
    parser.add_argument('--law', action='append', default=[], dest='laws', metavar='LAW',
                        help='a controller.law to compare: a built-in name or '
                        'package.module:Class (repeat: at least 2)')
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help="simulated duration [s] replacing the scenario's")
    parser.add_argument('--set', action='append', default=[], dest='sets',
                        metavar='NAME=VALUE', help='plant or controller parameter, pinned for '
                        'every law (repeatable; not controller.law)')
    parser.add_argument('--plant-set', action='append', default=[], dest='plant_sets',
                        metavar='NAME=VALUE', help='beam.* or plant.modes of the simulated '
                        'plant only (repeatable)')
    parser.add_argument('--params-file', default=None, metavar='FILE',
                        help='ROS parameter file (sections /**, flexlink_plant, '
                        'impedance_controller)')
    parser.add_argument('--output', default=None, metavar='DIR',
                        help='report folder (default runs/compare_<scenario>; never '
                        'overwritten)')
    parser.add_argument('--engine', choices=[e.value for e in Engine],
                        default=Engine.COMPILED.value,
                        help='as flexlink batch: compiled (default; the reference runs a law '
                        'it does not cover, saying why) or reference')
    parser.set_defaults(func=compare_command)


def _notice(text):
    print(f'flexlink: compare: {text}', file=sys.stderr, flush=True)


def _short(value):
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.4g}' if math.isfinite(value) else 'nan'
    return str(value)


def compare_command(args: argparse.Namespace) -> int:
    """``flexlink compare``; return the exit code."""
    from flexlink_msgs_py.errors import OutputError
    from flexlink_msgs_py.params import ParameterError
    from flexlink_impedance_controller.design.errors import DesignError
    from flexlink_impedance_controller.experiments.compare import (
        check_report_output, default_output, resolve_laws, run_laws, table_rows, write_report)
    from flexlink_impedance_controller.scenario.schema import ScenarioError

    try:
        check_report_output(args.output)
        resolved = resolve_laws(args.scenario, args.laws, args.sets, args.params_file,
                                args.duration, args.plant_sets)
    except (ScenarioError, ParameterError, DesignError, OutputError, ValueError) as error:
        print(f'flexlink: compare: {error}', file=sys.stderr)
        return 2
    results = run_laws(resolved, args.engine, _notice)
    target = Path(args.output) if args.output else default_output(resolved[0][1].scenario.name)
    write_report(target, results)
    rows = table_rows(results)
    shown = ('separations [-]', 'max |u| [rad/s^2]', 'settling time [s]',
             'force relative error [-]', 'stability verdict')
    print(f'{resolved[0][1].scenario.name}: ' + ', '.join(r.law for r in results))
    for row in rows:
        print(f'  {row["law"]}: ' + ', '.join(f'{name} {_short(row[name])}' for name in shown))
    print(f'report: {target}')
    for name in ('report.md', 'compare.png', 'compare.csv', 'compare.json'):
        print(f'  {name:<12} {target / name}')
    failed = [r for r in results if r.ran is None or r.ran.result.exit_code != 0]
    return 1 if failed else 0

"""The ``flexlink`` command line: one entry, one subcommand per job.

Subcommands are modules with ``register(subparsers)`` that add a parser whose ``func(args)``
returns the exit code: ``modes``, ``design``, ``run``, ``batch``, ``analyze``, ``sweep``,
``tune`` and ``bag``. Exit codes: 0 success, 1 the job ran and failed (a refused switch, an
unstable loop, a missed target), 2 bad input (file, parameter or argument), 130 interrupted.
"""

import argparse
import importlib
import sys

__all__ = ['main', 'build_parser', 'SUBCOMMAND_MODULES']

#: Modules providing subcommands, in the order ``flexlink --help`` lists them.
SUBCOMMAND_MODULES = (
    'flexlink_plant.cli_modes',
    'flexlink_impedance_controller.cli_design',
    'flexlink_impedance_controller.cli_run',
    'flexlink_impedance_controller.cli_sweep',
    'flexlink_impedance_controller.cli_tune',
    'flexlink_msgs_py.cli_bag',
)


def build_parser():
    """The argparse parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog='flexlink', description='Flexible-link impedance control: modes, design, runs '
        'through the ROS 2 node graph, ROS-free batch runs, analysis of bags, sweeps.')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
    subparsers.required = True
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name != name:
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv=None):
    """Entry point of ``flexlink``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print('flexlink: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())

"""``flexlink plot``: chosen series of a run folder or a bag, as a PNG and in a window.

``flexlink plot RUN`` reads a bag (a folder with ``metadata.yaml``), a run folder of
``flexlink run`` (its ``bag/``) or of ``flexlink batch --csv`` (its ``run.csv``), draws the
series of ``--series`` (default ``tip,force,q1,u``) one panel each on a shared time axis,
writes them to a PNG (``--output``, default ``plot_<series>.png`` in the run's analysis
folder) and says where; with a display (a matplotlib backend that opens windows) it also
shows them until the window is closed, unless ``--no-show``.
"""

import argparse
import sys
from typing import TYPE_CHECKING
from pathlib import Path

from flexlink_impedance_controller.analysis.views import plot_series_names

# NumPy, the figures and the bag readers are imported by the functions that use them, not here:
# building the flexlink parser (register) imports this module, and needs only the series' names.

if TYPE_CHECKING:
    from flexlink_impedance_controller.runs.data import RunData

__all__ = ['register', 'plot_command', 'parse_series', 'DEFAULT_SERIES', 'read_run_csv']

#: The series drawn without ``--series``.
DEFAULT_SERIES = ('tip', 'force', 'q1', 'u')
PROG = 'flexlink plot'


def parse_series(text: str) -> tuple:
    """``--series`` text (comma-separated names) -> tuple of names, checked.

    Raises
    ------
    argparse.ArgumentTypeError
        Naming the unknown series and every allowed one (a one-line error, exit 2).
    """
    names = tuple(part.strip() for part in text.split(','))
    allowed = plot_series_names()
    unknown = [name for name in names if name not in allowed]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f'unknown series {", ".join(repr(n) for n in unknown) or repr(text)}; allowed: '
            f'{", ".join(allowed)} (comma-separated)')
    return names


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``plot`` to an argparse subparsers object."""
    plot = subparsers.add_parser('plot', help='plot series of a run folder or a bag',
                                 description=__doc__.split('\n\n')[1].replace('\n', ' '))
    plot.add_argument('run', metavar='RUN', help='bag or run folder')
    plot.add_argument('--series', type=parse_series, default=DEFAULT_SERIES,
                      metavar='A,B,...', help='series to draw, comma-separated, from: '
                      + ', '.join(plot_series_names()) + f' (default {",".join(DEFAULT_SERIES)})')
    plot.add_argument('--output', default=None, metavar='PNG',
                      help='the PNG written (default plot_<series>.png in the run folder, or '
                      'in <bag>_analysis for a bag outside one)')
    plot.add_argument('--no-show', action='store_true',
                      help='write the PNG only, even with a display')
    plot.set_defaults(func=plot_command)


def _fail(message, code=2):
    print(f'{PROG}: {message}', file=sys.stderr)
    return code


def read_run_csv(path: Path) -> 'RunData':
    """A ``run.csv`` of ``flexlink batch --csv`` (or ``analyze --csv``) as a RunData.

    The headers are ``name [unit]`` (``q_1 [m kg^0.5]`` for the modes); the folder's
    ``scenario.yaml`` (the effective scenario, when it is not the file itself) names the
    figure, and its ``summary.json`` gives the wall.
    """
    import json

    import numpy as np

    from flexlink_impedance_controller.runs.data import RunData

    with open(path) as stream:
        header = [cell.strip() for cell in stream.readline().split(',')]
    names = [cell.split(' [')[0] for cell in header]
    data = np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2)
    columns = {name: data[:, i] for i, name in enumerate(names)}

    def modes(prefix):
        found = sorted((int(n[len(prefix):]), n) for n in columns
                       if n.startswith(prefix) and n[len(prefix):].isdigit())
        return np.column_stack([columns[n] for _, n in found])

    fields: dict = {name: columns[name] for name in ('t', 'theta', 'theta_dot', 'x', 'x_dot',
                                                     'force', 'tau', 'u', 'x_d', 's', 'eta',
                                                     'impedance_error') if name in columns}
    metadata: dict = {}
    scenario_file = path.parent / 'scenario.yaml'  # the effective scenario, when written
    if scenario_file.is_file():
        metadata['scenario'] = scenario_file.read_text()
    summary = path.parent / 'summary.json'
    if summary.is_file():
        wall = json.loads(summary.read_text()).get('wall_position_m')
        if isinstance(wall, (int, float)) and not isinstance(wall, bool):
            metadata['wall.position'] = float(wall)
    return RunData(q=modes('q_'), q_dot=modes('q_dot_'), metadata=metadata, **fields)


def _load(path: Path):
    """(RunData, default output folder) of a bag or run folder, or raise ValueError."""
    from flexlink_msgs_py.bag.metadata import BagError

    from flexlink_impedance_controller.runs.bag_data import run_from_bag
    from flexlink_impedance_controller.cli.run import analysis_folder, RUN_BAG_NAME

    bag_dir = None
    if (path / 'metadata.yaml').is_file():
        bag_dir = path
    elif (path / RUN_BAG_NAME / 'metadata.yaml').is_file():
        bag_dir = path / RUN_BAG_NAME
    if bag_dir is not None:
        try:
            return run_from_bag(bag_dir), analysis_folder(bag_dir)
        except BagError as error:
            raise ValueError(str(error)) from None
    if (path / 'run.csv').is_file():
        try:
            return read_run_csv(path / 'run.csv'), path
        except (OSError, ValueError, KeyError, IndexError) as error:
            raise ValueError(f'{path / "run.csv"}: not a run table ({error})') from None
    raise ValueError(f'{path}: not a bag or a run folder (no metadata.yaml, no bag/, no '
                     'run.csv; a batch run keeps its series with --csv)')


def _interactive_backend() -> bool:
    from flexlink_impedance_controller.cli.watch import _interactive_backend as interactive
    return interactive()


def plot_command(args: argparse.Namespace) -> int:
    """``flexlink plot``; return the exit code."""
    from flexlink_impedance_controller.analysis.figures import draw_series

    path = Path(args.run)
    try:
        run, folder = _load(path)
    except ValueError as error:
        return _fail(' '.join(str(error).split()))
    output = Path(args.output) if args.output else folder / f'plot_{"_".join(args.series)}.png'
    try:
        figure = draw_series(run, args.series, str(path))
    except KeyError as error:
        return _fail(f'--series: {error.args[0]}')
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(output, dpi=110)
    except OSError as error:
        return _fail(f'{output}: cannot write the figure ({error.strerror})', 1)
    print(f'{PROG}: wrote {output}', flush=True)
    if not args.no_show and _interactive_backend():
        import matplotlib.pyplot as plt
        window = plt.figure(figsize=figure.get_size_inches())
        draw_series(run, args.series, str(path), window)
        plt.show()
    return 0

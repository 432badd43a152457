"""``flexlink run``, ``flexlink batch`` and ``flexlink analyze``: the paper's experiments.

``run`` starts the node graph (plant, controller, scenario, bag recorder) for a scenario,
records a bag under ``runs/<timestamp>_<scenario>/bag``, stops the nodes when the scenario
ends and analyses the bag into figures, ``summary.json`` and ``report.md``. ``batch`` runs the
same plant, controller and schedule code without ROS. ``analyze`` reads a bag with rosbags and
writes the same outputs.
"""

import argparse
from contextlib import contextmanager
import json
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, TYPE_CHECKING

from flexlink_msgs_py.errors import one_line

from flexlink_impedance_controller.runs.engines import Engine
from flexlink_impedance_controller.runs.progress import ProgressLine, time_left_text
from flexlink_impedance_controller.runs.folder import (
    check_output, create_run_folder, read_status, RunState, RunStatus, write_summary)

if TYPE_CHECKING:
    from flexlink_impedance_controller.runs.parameters import RunParameters

# The parameter route, the engines, the graph, the bags and the analysis are imported by the
# functions that use them, not here: building the flexlink parser (register) imports this
# module, and needs only argparse and the light modules above.

__all__ = ['register', 'run_command', 'batch_command', 'analyze_command',
           'node_parameters', 'analysis_folder', 'RUN_BAG_NAME']

#: The bag's name inside a run folder (``runs/<run>/bag``).
RUN_BAG_NAME = 'bag'


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``run``, ``batch`` and ``analyze`` to an argparse subparsers object."""
    run = subparsers.add_parser('run', help='run scenarios through the ROS 2 node graph',
                                description=run_command.__doc__)
    run.add_argument('scenarios', nargs='+', metavar='SCENARIO', help='scenario YAML file(s)')
    _common(run)
    mode = run.add_mutually_exclusive_group()
    mode.add_argument('--single-process', dest='processes', action='store_false',
                      help='run the four nodes in one executor in this process (default: three to '
                      'four times as fast, see bench/README.md)')
    mode.add_argument('--processes', dest='processes', action='store_true',
                      help='run plant, controller, scenario and recorder as four processes, '
                      'each what ros2 run starts')
    run.set_defaults(processes=False)
    run.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                     help='bag storage (default mcap)')
    run.add_argument('--no-analyze', action='store_true', help='record only')
    _no_figures(run)
    run.add_argument('--timeout', type=_positive_seconds, default=None, metavar='S',
                     help='wall-clock limit [s], > 0 (default: 60 s + 20 x the duration); a '
                     'run that reaches it fails (exit 1)')
    run.add_argument('--domain-id', type=int, default=None, metavar='N',
                     help='ROS domain of the graph (default: ROS_DOMAIN_ID, or 0, unless '
                     'another flexlink run holds it; then the first free one of 1 to 101)')
    run.set_defaults(func=run_command)

    batch = subparsers.add_parser('batch', help='run scenarios without ROS (same code)',
                                  description=batch_command.__doc__)
    batch.add_argument('scenarios', nargs='+', metavar='SCENARIO')
    _common(batch)
    batch.add_argument('--json', action='store_true', help='print the summary as JSON')
    batch.add_argument('--figures', action='store_true', help='also write the figures')
    batch.add_argument('--engine', choices=[e.value for e in Engine],
                       default=Engine.COMPILED.value,
                       help='compiled (default: bit-identical, the reference runs where it does '
                       'not cover a run, saying why) or reference (the Python loop)')
    batch.set_defaults(func=batch_command)

    analyze = subparsers.add_parser('analyze', help='analyse recorded bags',
                                    description=analyze_command.__doc__)
    analyze.add_argument('bags', nargs='+', metavar='BAG')
    analyze.add_argument('--output', metavar='DIR', default=None,
                         help='where to write (default: the run folder when BAG is a run '
                         "folder's bag/, else <BAG>_analysis beside the bag)")
    analyze.add_argument('--csv', action='store_true', help='export every topic as CSV')
    analyze.add_argument('--json', action='store_true', help='print the summary as JSON')
    _no_figures(analyze)
    analyze.set_defaults(func=analyze_command)


def _positive_seconds(text):
    """argparse type of ``--timeout``: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number of seconds, found {text!r}') \
            from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be a finite number of seconds > 0, found '
                                         f'{text!r}')
    return value


@contextmanager
def _no_partial_outputs(folder):
    """Remove what the block wrote into ``folder`` when it fails (a full disk mid-figure)."""
    folder = Path(folder)
    before = set(folder.iterdir()) if folder.is_dir() else set()
    try:
        yield
    except BaseException:
        for path in set(folder.iterdir()) - before if folder.is_dir() else ():
            if path.is_file() and path.name != 'status.json':
                try:
                    path.unlink()
                except OSError:
                    pass
        raise


def _no_figures(parser):
    parser.add_argument('--no-figures', dest='figures', action='store_false',
                        help='analyse into summary.json only, without report.md and the '
                        'figures (as batch without --figures); the figures take most of an '
                        'analysis')


def _common(parser):
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help="simulated duration [s] replacing the scenario's")
    parser.add_argument('--set', action='append', default=[], dest='sets',
                        metavar='NAME=VALUE', help='plant or controller parameter, pinned for '
                        'the whole run (repeatable)')
    parser.add_argument('--plant-set', action='append', default=[], dest='plant_sets',
                        metavar='NAME=VALUE', help='beam.* or plant.modes of the simulated '
                        'plant only: the controller keeps designing on the nominal values '
                        '(repeatable)')
    parser.add_argument('--params-file', default=None, metavar='FILE',
                        help='ROS parameter file (sections /**, flexlink_plant, '
                        'impedance_controller)')
    parser.add_argument('--output', default=None, metavar='DIR',
                        help='run folder (default runs/<timestamp>_<scenario>)')
    parser.add_argument('--csv', action='store_true', help='also export CSV tables')


def _notice(text):
    print(f'flexlink: batch: {text}', file=sys.stderr, flush=True)


def _fail(message, code=2):
    print(f'flexlink: {message}', file=sys.stderr)
    return code


def _run_dir(args, scenario, suffix=''):
    """A new run folder for ``scenario`` (see :func:`runfolder.create_run_folder`)."""
    return create_run_folder(args.output, scenario.name,
                             bool(args.output) and len(args.scenarios) == 1, suffix)


def _load(args):
    """Resolve every scenario's parameters (the one route) and check the output location,
    before anything starts."""
    from flexlink_impedance_controller.runs.parameters import resolve_run
    from flexlink_impedance_controller.scenario.schema import load_scenario

    loaded = [(path, resolve_run(load_scenario(path), args.sets, args.params_file,
                                 args.duration, args.plant_sets)) for path in args.scenarios]
    check_output(args.output, bool(args.output) and len(args.scenarios) == 1)
    return loaded


def _analyze_run(run, folder, exit_code, end_reason, engine, wall_time_s=None, csv=False,
                 tables=None, figures=True, batch_engine=None):
    """Summary, claims, report and figures of one run into ``folder``; return the summary.

    ``summary.json`` is written by :func:`runfolder.write_summary`, the one writer.
    """
    from flexlink_impedance_controller.analysis.claims import claims
    from flexlink_impedance_controller.analysis.metrics import summarize
    from flexlink_impedance_controller.analysis.report import (
        tuned_comparison, write_csv, write_report)
    from flexlink_impedance_controller.runs.data import run_columns, run_setup

    summary = summarize(run)
    claim_list = claims(run, summary)
    setup = run_setup(run)
    summary['setup'] = None if setup is None else setup.as_dict()
    if figures:
        comparison = tuned_comparison(run, summary)
        write_report(folder, run, summary, claim_list, comparison)
        if comparison is not None:
            summary['paper_rule_comparison'] = comparison
    if csv:
        write_csv(folder, tables if tables is not None else {'run': run_columns(run)})
    used, fallback = (None, None) if batch_engine is None else \
        (batch_engine.engine.value, batch_engine.fallback)
    return write_summary(folder, summary, claim_list, exit_code, end_reason, engine,
                         wall_time_s, used, fallback)


def _print_outputs(folder, summary):
    print(f'  folder:  {folder}')
    for name in ('bag', 'summary.json', 'report.md', 'overview.png'):
        if (folder / name).exists():
            print(f'  {name:<8} {folder / name}')
    verdicts = {}
    for claim in summary.get('claims', []):
        verdicts[claim['verdict']] = verdicts.get(claim['verdict'], 0) + 1
    print('  claims:  ' + ', '.join(f'{n} {v}' for v, n in sorted(verdicts.items())))


# --- batch -----------------------------------------------------------------------------------

def batch_command(args: argparse.Namespace) -> int:
    """Run scenarios with the ROS-free engine and write summary.json (and figures)."""
    from flexlink_msgs_py.params import ParameterError
    from flexlink_plant.plant import PlantDiverged
    from flexlink_impedance_controller.analysis.figures import write_overlay
    from flexlink_impedance_controller.design.errors import DesignError
    from flexlink_impedance_controller.runs.engines import choose_engine, run_engine
    from flexlink_impedance_controller.scenario.schema import ScenarioError

    try:
        loaded = _load(args)
    except (ScenarioError, ParameterError, DesignError, ValueError) as error:
        return _fail(str(error))
    code = 0
    runs = {}
    for path, parameters in loaded:
        scenario = parameters.scenario
        folder = _run_dir(args, scenario, '_batch')
        status = RunStatus(folder, scenario.name, 'batch', scenario.duration_s)
        _write_inputs(folder, path, parameters)
        # The reference, saying why, where the compiled engine does not cover the run; the
        # compiled engine's first use in an environment compiles it (said, and not timed).
        engine, fallback = choose_engine(parameters, args.engine, _notice)
        started = time.perf_counter()
        try:
            ran = run_engine(parameters, engine, fallback)
            result = ran.result
        except KeyboardInterrupt:
            status.finish(RunState.INTERRUPTED, 130, 'interrupted')
            raise
        except PlantDiverged as error:
            status.finish(RunState.FAILED, 1, str(error))
            return _fail(f'{scenario.source}: {error}', 1)
        wall = time.perf_counter() - started
        try:
            with _no_partial_outputs(folder):
                summary = _analyze_run(result.run, folder, result.exit_code, result.reason,
                                       'batch', wall, args.csv, figures=args.figures,
                                       batch_engine=ran)
        except KeyboardInterrupt:
            status.finish(RunState.INTERRUPTED, 130, 'interrupted during the analysis',
                          result.run.t[-1])
            raise
        except OSError as error:
            reason = f'{result.reason}; the analysis could not be written ({_os_reason(error)})'
            status.finish(RunState.FAILED, 1, reason, result.run.t[-1], wall)
            return _fail(f'{scenario.name}: {reason}', 1)
        status.finish(RunState.COMPLETE if result.exit_code == 0 else RunState.FAILED,
                      result.exit_code, result.reason, result.run.t[-1], wall)
        runs[scenario.name] = result.run
        if args.json:
            print(json.dumps(summary, indent=2))
            print(f'{scenario.name}: run folder {folder}', file=sys.stderr)
        else:
            print(f'{scenario.name}: {result.reason}; {result.run.t[-1]:.3f} s simulated in '
                  f'{wall:.3f} s')
            _print_outputs(folder, summary)
        code = max(code, result.exit_code)
    if len(runs) > 1:
        folder = create_run_folder(args.output, 'overlay', False)
        write_overlay(folder, runs)
        print(f'overlay: {folder}')
    return code


def _os_reason(error):
    where = f'{error.filename}: ' if getattr(error, 'filename', None) else ''
    return f'{where}{error.strerror or one_line(error)}'


def _write_inputs(folder, path, parameters):
    """The effective scenario of the run, when it is not the file itself; return its path."""
    if parameters.scenario.raw_text == Path(path).read_text():
        return Path(path).resolve()
    scenario_file = folder / 'scenario.yaml'
    scenario_file.write_text(parameters.scenario.raw_text)
    return scenario_file


# --- analyze ---------------------------------------------------------------------------------

def analyze_command(args: argparse.Namespace) -> int:
    """Analyse bags: figures, summary.json, report.md (and CSV) of each bag.

    A run folder's bag (``runs/<run>/bag``) is analysed into its run folder; any other bag
    ``B`` into ``B_analysis`` beside it; ``--output`` names the folder.
    """
    from flexlink_msgs_py.bag.metadata import BagError
    from flexlink_impedance_controller.analysis.figures import write_overlay
    from flexlink_impedance_controller.runs.bag_data import run_from_bag, topic_tables
    runs = {}
    code = 0
    for path in args.bags:
        path = Path(path)
        if not (path / 'metadata.yaml').is_file() and \
                (path / RUN_BAG_NAME / 'metadata.yaml').is_file():
            path = path / RUN_BAG_NAME  # a run folder: its bag
        if not (path / 'metadata.yaml').is_file():
            return _fail(f'{path}: not a bag or a run folder (no metadata.yaml, no bag/); '
                         'if it is a bag of a recording that crashed: flexlink bag repair '
                         f'{path}')
        reading = _ReadingProgress(path)
        try:
            run = run_from_bag(path, reading)
        except BagError as error:
            return _fail(str(error))
        reading.done()
        folder = Path(args.output) if args.output else analysis_folder(path)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            return _fail(f'--output {folder}: cannot create the folder ({error.strerror})')
        # The run's own outcome (status.json of its folder) is kept in the summary.
        status = read_status(path.parent)
        try:
            with _no_partial_outputs(folder):
                summary = _analyze_run(run, folder, status.get('exit_code'),
                                       status.get('end_reason', ''), 'ros',
                                       status.get('wall_time_s'), args.csv,
                                       topic_tables(path) if args.csv else None, args.figures)
        except OSError as error:
            return _fail(f'{path}: the analysis could not be written ({_os_reason(error)})', 1)
        name = (run.metadata.get('scenario') or {}).get('name', path.name)
        runs[f'{name}'] = run
        if args.json:
            print(json.dumps(summary, indent=2))
            print(f'{path}: analysis in {folder}', file=sys.stderr)
        else:
            print(f'{path}:')
            _print_outputs(folder, summary)
        # 1 for a run judged not stable (diverged, growing, limit cycle); a run too short to
        # judge ('stable' null) is not a failure.
        code = max(code, 1 if summary.get('stable') is False else 0)
    if len(runs) > 1 and args.figures:
        folder = Path(args.output) if args.output else create_run_folder(None, 'overlay', False)
        write_overlay(folder, runs)
        print(f'overlay figures: {folder}')
    return code


class _ReadingProgress:
    """``progress(read, total)`` of a bag being read: a progress line with the time left once
    the reading has taken :data:`QUIET_S` (a short bag reads without one)."""

    #: Wall time [s] a bag is read before its progress is shown.
    QUIET_S = 2.0

    def __init__(self, path):
        self.path = path
        self.read = self.total = 0
        self.started = time.monotonic()
        self.line = ProgressLine(self._text)

    def _text(self, elapsed):
        return (f'analyze: reading {self.path}: {self.read:,} of {self.total:,} messages, '
                f'{time_left_text(self.read, self.total, time.monotonic() - self.started)}')

    def __call__(self, read, total):
        self.read, self.total = read, total
        if time.monotonic() - self.started >= self.QUIET_S:
            self.line.show()

    def done(self):
        """The last line, when any was shown, and what comes next."""
        if self.line.shown:
            self.read = self.total
            self.line.show(force=True)
            if self.line.interactive:
                print(file=sys.stderr)
            print(f'analyze: {self.path} read in {time.monotonic() - self.started:.1f} s; '
                  'summary, report and figures', file=sys.stderr, flush=True)


def analysis_folder(bag_dir: Path) -> Path:
    """Where ``flexlink analyze`` writes the analysis of ``bag_dir`` without ``--output``.

    Parameters
    ----------
    bag_dir : Path
        A bag directory (it holds ``metadata.yaml``).

    Returns
    -------
    Path
        The run folder when the bag is a run folder's ``bag/`` (the name ``flexlink run``
        gives it), else ``<bag>_analysis`` beside the bag: never the bag's parent itself,
        where a second analysis would overwrite the first one's files.
    """
    bag_dir = Path(bag_dir)
    if bag_dir.name == RUN_BAG_NAME:
        return bag_dir.parent
    return bag_dir.with_name(f'{bag_dir.name}_analysis')


# --- run -------------------------------------------------------------------------------------

def node_parameters(parameters: 'RunParameters', scenario_path: Path, bag_dir: Path,
                    storage: str) -> dict[str, Any]:
    """The ROS parameter file of a run: one section per node.

    Parameters
    ----------
    parameters : RunParameters
        From :func:`~flexlink_impedance_controller.runs.parameters.resolve_run`.
    scenario_path : path
        The effective scenario file the scenario node and the recorder read.
    bag_dir : path
    storage : str

    Notes
    -----
    The sections are keyed ``/**/<node>`` so that they apply in any namespace.
    """
    from flexlink_impedance_controller.runs.parameters import CONTROLLER_NODE, PLANT_NODE

    supervised = {'run.exit_on_end': False}  # flexlink run stops its nodes itself
    return {
        f'/**/{PLANT_NODE}': {'ros__parameters': dict(parameters.plant_node_values(),
                                                      **supervised)},
        f'/**/{CONTROLLER_NODE}': {'ros__parameters': dict(parameters.controller,
                                                           **supervised)},
        '/**/scenario': {'ros__parameters': {'scenario_file': str(scenario_path)}},
        '/**/bag_recorder': {'ros__parameters': {'output': str(bag_dir), 'storage': storage,
                                                 'scenario_file': str(scenario_path),
                                                 **supervised}},
    }


def _ros_yaml(sections):
    """Dump with floats kept as floats (``1.0``, not ``1``) so ROS types match."""
    import yaml

    def fix(value):
        if isinstance(value, dict):
            # An empty list has no ROS type: leave it out (the node's default is empty).
            return {k: fix(v) for k, v in value.items() if v != []}
        if isinstance(value, (list, tuple)):
            return [float(v) for v in value]
        return value
    return yaml.safe_dump(fix(sections), sort_keys=False)


def run_command(args: argparse.Namespace) -> int:
    """Run scenarios through the ROS 2 node graph, record bags and analyse them."""
    from flexlink_msgs_py.domains import DomainError
    from flexlink_msgs_py.params import ParameterError
    from flexlink_impedance_controller.design.errors import DesignError
    from flexlink_impedance_controller.scenario.schema import ScenarioError

    try:
        loaded = _load(args)
    except (ScenarioError, ParameterError, DesignError, ValueError) as error:
        return _fail(str(error))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        domain = _reserve_domain(args.domain_id)
    except DomainError as error:
        return _fail(str(error))
    with domain:
        return _run_all(args, loaded, domain.domain_id)


def _reserve_domain(requested):
    """The run's ROS domain: requested, else ROS_DOMAIN_ID (or 0) if free, else a free one.

    Every concurrent ``flexlink run`` on this machine gets a domain of its own
    (:mod:`flexlink_msgs_py.domains`), so runs never exchange a message.
    """
    from flexlink_msgs_py.domains import DomainError, reserve_domain

    if requested is not None:
        return reserve_domain(requested)
    text = os.environ.get('ROS_DOMAIN_ID', '').strip() or '0'
    try:
        wanted = int(text)
    except ValueError:
        wanted = None
    if wanted is None or not 0 <= wanted <= 232:
        raise DomainError(f'ROS_DOMAIN_ID={text!r} refused: must be an integer in [0, 232] '
                          '(the ids ROS 2 maps to ports); unset it or give --domain-id')
    try:
        return reserve_domain(wanted)
    except DomainError:
        reservation = reserve_domain()
        print(f'flexlink: ROS domain {wanted} is used by another flexlink run; this run uses '
              f'ROS domain {reservation.domain_id}', file=sys.stderr, flush=True)
        return reservation


def _run_all(args, loaded, domain_id):
    """The body of :func:`run_command`: each scenario's graph, bag and analysis."""
    from flexlink_msgs_py.bag.metadata import BagError
    from flexlink_impedance_controller.analysis.figures import write_overlay
    from flexlink_impedance_controller.nodes.graph import run_processes, run_single, safe_stop

    code = 0
    runs = {}
    for path, parameters in loaded:
        scenario = parameters.scenario
        folder = _run_dir(args, scenario)
        status = RunStatus(folder, scenario.name, 'ros', scenario.duration_s)
        bag_dir = folder / RUN_BAG_NAME
        scenario_file = _write_inputs(folder, path, parameters)
        params = node_parameters(parameters, scenario_file, bag_dir, args.storage)
        params_file = folder / 'params.yaml'
        params_file.write_text(_ros_yaml(params))
        timeout = args.timeout if args.timeout is not None else 60.0 + 20.0 * scenario.duration_s
        print(f'{scenario.name}: {scenario.duration_s:g} s simulated, '
              f'{"four processes" if args.processes else "one process"}, ROS domain '
              f'{domain_id}, bag {bag_dir}', flush=True)
        runner = run_processes if args.processes else run_single
        try:
            with safe_stop():
                result, message, wall, recorded = runner(params_file, scenario, timeout,
                                                         domain_id, status)
        except KeyboardInterrupt:
            status.finish(RunState.INTERRUPTED, 130, 'interrupted; the bag is closed and kept')
            raise
        if sys.stderr.isatty():
            print(file=sys.stderr)
        print(f'{scenario.name}: {message} ({wall:.1f} s wall)', flush=True)
        code = max(code, result)
        if not (bag_dir / 'metadata.yaml').is_file():
            status.finish(RunState.FAILED, 1, f'{message}; no readable bag', wall_time_s=wall)
            print(f'  no readable bag in {bag_dir}', file=sys.stderr)
            return max(code, 1)
        if not recorded:  # the bag stops where the recorder failed: not analysed as it is
            status.finish(RunState.FAILED, 1, f'{message}; the bag is incomplete',
                          wall_time_s=wall)
            print(f'  the bag is incomplete: flexlink bag repair {bag_dir}, then flexlink '
                  f'analyze {bag_dir}', file=sys.stderr)
            return max(code, 1)
        state = RunState.COMPLETE if result == 0 else RunState.FAILED
        if args.no_analyze:
            status.finish(state, result, message, wall_time_s=wall)
            continue
        from flexlink_impedance_controller.runs.bag_data import run_from_bag, topic_tables
        try:
            with _no_partial_outputs(folder):
                run = run_from_bag(bag_dir)
                summary = _analyze_run(run, folder, result, message, 'ros', wall, args.csv,
                                       topic_tables(bag_dir) if args.csv else None,
                                       args.figures)
        except KeyboardInterrupt:
            status.finish(RunState.INTERRUPTED, 130, f'{message}; interrupted during the '
                          'analysis (the bag is complete: flexlink analyze it)')
            raise
        except (BagError, OSError) as error:
            # The run ended (here, a failed run's bag may hold nothing to analyse): the job
            # failed, its input was fine.
            why = one_line(error) if isinstance(error, BagError) else _os_reason(error)
            status.finish(RunState.FAILED, 1, f'{message}; not analysed: {why}',
                          wall_time_s=wall)
            print(f'  not analysed: {why}', file=sys.stderr)
            code = max(code, 1)
            continue
        status.finish(state, result, message, run.t[-1], wall)
        _print_outputs(folder, summary)
        runs[scenario.name] = run
    if len(runs) > 1 and args.figures:
        folder = create_run_folder(args.output, 'overlay', False)
        write_overlay(folder, runs)
        print(f'overlay figures: {folder}')
    return code

"""Full-scenario sweeps: one complete run per grid point of any parameters (no rclpy).

Each point is the run ``flexlink batch SCENARIO --duration D --set NAME=VALUE ...`` would make
for its parameters (the compiled engine :func:`.compiled_engine.run_fast`, bit-identical to
the batch engine; the route is resolved once per point, and designs and plants that repeat
are built once per worker), reduced with :func:`.metrics.summarize` plus ``peak_force_n`` and
``settling_time_s``. A point whose parameters are refused (a value out of range, a design the
controller refuses) is recorded with its reason.

Points run in chunks on local worker processes or as tasks on a Dask cluster. Results are
appended to ``points.jsonl`` in the output folder as they arrive, so an interrupted sweep keeps
what it finished; running the same sweep into the same folder again computes only the missing
points (``sweep.json`` holds the sweep's definition, checked on resume). The CSV table and the
maps of a sweep, with the linear sampled loop's boundary drawn on them, are in
:mod:`.simulated_sweep_maps`.
"""

from concurrent.futures import CancelledError
from dataclasses import dataclass, field
from enum import Enum
import hashlib
import json
import math
import os
from pathlib import Path
import time
from typing import Any, Callable, Sequence

import numpy as np

from flexlink_msgs_py.blas import one_blas_thread
from flexlink_msgs_py.errors import InputError, OutputError
from flexlink_msgs_py.params import ParameterError
from flexlink_plant.params import PLANT_SPECS
from flexlink_plant.plant import PlantDiverged

from flexlink_impedance_controller.runs.engines import prepare_compiled
from flexlink_impedance_controller.runs.compiled_engine import run_resolved_point
from flexlink_impedance_controller.analysis.metrics import summarize
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.runs.folder import json_ready
from flexlink_impedance_controller.runs.parameters import resolve_run
from flexlink_impedance_controller.scenario.schema import Scenario, ScenarioError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_impedance_controller.experiments.simulated_sweep_linear import resolved_linear_radius
from flexlink_impedance_controller.experiments.workers import ordered_map

__all__ = ['PointStatus', 'Axis', 'parse_axis', 'grid_values', 'grid_points',
           'SimSweep', 'run_simsweep', 'read_results', 'read_definition', 'SweepFileError',
           'check_sweep_output', 'connect_scheduler', 'RESULTS_FILE', 'SPEC_FILE',
           'CONNECT_TIMEOUT_S']


class PointStatus(str, Enum):
    """Outcome of one grid point (the ``status`` of its record)."""

    OK = 'ok'
    REFUSED = 'refused'


#: Results, one JSON object per line, appended as points finish.
RESULTS_FILE = 'points.jsonl'
#: The sweep's definition, written first and checked on resume.
SPEC_FILE = 'sweep.json'
#: Band around the final force inside which the force has settled (relative).
SETTLE_BAND = 0.05

_SPECS = {spec.name: spec for spec in PLANT_SPECS + CONTROLLER_NODE_SPECS}
#: Set by the run itself (from the scenario's duration or --duration): not an axis.
_RUN_OWNED = ('plant.duration',)
#: Wall time a Dask scheduler has to answer before the sweep gives up [s].
CONNECT_TIMEOUT_S = 10.0


class SweepFileError(InputError):
    """A sweep folder's file (``sweep.json``, ``points.jsonl``) that cannot be used."""


@dataclass(frozen=True)
class Axis:
    """One swept parameter.

    Attributes
    ----------
    name : str
        Plant or controller parameter (as ``--set`` takes it).
    low, high : float
        Range, both ends included (in the parameter's unit).
    log : bool
        Logarithmic spacing (``low > 0``).
    own : tuple of ParamSpec
        The own parameters of the scenario's law (:mod:`.law_parameters`), axes too.
    """

    name: str
    low: float
    high: float
    log: bool = False
    own: tuple = field(default=(), compare=False, repr=False)

    @property
    def spec(self):
        """The swept parameter's spec."""
        return _SPECS.get(self.name) or next(s for s in self.own if s.name == self.name)

    def __post_init__(self):
        known = set(_SPECS) | {spec.name for spec in self.own}
        if self.name not in known:
            raise ParameterError(f'--axis {self.name}: unknown parameter; known: '
                                 + ', '.join(sorted(known)))
        kind = self.spec.kind
        if kind not in (float, int):
            raise ParameterError(f'--axis {self.name}: expected a float or int parameter, '
                                 f'found a {kind.__name__} parameter')
        for label in ('low', 'high'):
            value = getattr(self, label)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ParameterError(f'--axis {self.name}: {label} must be a finite number, '
                                     f'found {value!r}')
        if self.name in _RUN_OWNED:
            raise ParameterError(f'--axis {self.name}: set by the run from the duration '
                                 '(--duration), not a parameter a point can take')
        if not self.low < self.high:
            raise ParameterError(f'--axis {self.name}: expected LOW < HIGH, found '
                                 f'{self.low!r}:{self.high!r}')
        spec = self.spec
        for label, value in (('LOW', self.low), ('HIGH', self.high)):
            outside = (spec.low is not None and (value < spec.low or (
                spec.low_open and value == spec.low))) or (spec.high is not None and (
                    value > spec.high or (spec.high_open and value == spec.high)))
            if outside:
                raise ParameterError(f'--axis {self.to_text()}: {label} {value!r} is outside '
                                     f'{self.name} = {spec.rule()}: every point there would be '
                                     'refused')
        if self.log and self.low <= 0.0:
            raise ParameterError(f'--axis {self.name}: log spacing needs LOW > 0, found '
                                 f'{self.low!r}')

    @property
    def is_int(self) -> bool:
        """True for an integer parameter (values are rounded)."""
        return self.spec.kind is int

    @property
    def distinct_values(self) -> float:
        """How many different values the axis can take (integers in range; inf for floats)."""
        if not self.is_int:
            return math.inf
        return math.floor(self.high) - math.ceil(self.low) + 1

    def to_text(self) -> str:
        """The ``NAME=LOW:HIGH[:log]`` form."""
        return f'{self.name}={self.low!r}:{self.high!r}' + (':log' if self.log else '')


def parse_axis(text: str, own: Sequence[Any] = ()) -> 'Axis':
    """Parse ``NAME=LOW:HIGH[:log]``.

    Parameters
    ----------
    text : str
    own : tuple of ParamSpec
        The own parameters of the scenario's law (:func:`.parameters.run_law`): names an
        axis may take besides the plant's and the controller's.

    Returns
    -------
    Axis

    Raises
    ------
    ParameterError
        With the text and what was expected.
    """
    if not isinstance(text, str):
        raise TypeError(f'axis must be a str NAME=LOW:HIGH[:log], found {type(text).__name__}')
    name, sep, rest = text.partition('=')
    parts = rest.split(':')
    if not sep or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != 'log'):
        raise ParameterError(f'--axis {text!r}: expected NAME=LOW:HIGH or NAME=LOW:HIGH:log')
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise ParameterError(f'--axis {text!r}: LOW and HIGH must be numbers, found '
                             f'{parts[0]!r} and {parts[1]!r}') from None
    return Axis(name.strip(), low, high, len(parts) == 3, tuple(own))


def _per_axis(points, n_axes):
    """The largest m with m ** n_axes <= points."""
    m = max(1, int(round(points ** (1.0 / n_axes))))
    while m ** n_axes > points:
        m -= 1
    while (m + 1) ** n_axes <= points:
        m += 1
    return m


def grid_values(axes: Sequence['Axis'], points: int) -> list[list[Any]]:
    """Values of each axis: ``points`` split evenly, ``floor(points ** (1 / n))`` each.

    Parameters
    ----------
    axes : sequence of Axis
    points : int
        Total points wanted (>= 1); the grid holds ``m ** len(axes)`` <= points.

    Returns
    -------
    list of list
        Per axis its values (floats, or ints for integer parameters).
    """
    if not axes:
        raise ValueError('at least one axis expected, found none')
    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise ValueError(f'points must be an integer >= 1, found {points!r}')
    m = _per_axis(points, len(axes))
    if m == 1 and points > 1:
        raise ParameterError(f'--points {points} over {len(axes)} axes gives 1 value per axis '
                             f'(a grid of 1 point): give at least {2 ** len(axes)} points for '
                             '2 values per axis')
    for axis in axes:
        if m > axis.distinct_values:
            raise ParameterError(f'--axis {axis.to_text()}: {m} values per axis asked '
                                 f'(--points {points} over {len(axes)} axes), but only '
                                 f'{axis.distinct_values} integers lie in that range: values '
                                 f'would repeat; give fewer points or one axis')
    values = []
    for axis in axes:
        if m == 1:
            row = np.array([axis.low])
        elif axis.log:
            row = np.geomspace(axis.low, axis.high, m)
        else:
            row = np.linspace(axis.low, axis.high, m)
        values.append([int(round(v)) for v in row] if axis.is_int else [float(v) for v in row])
    return values


def grid_points(axes: Sequence['Axis'], points: int) -> list[dict[str, Any]]:
    """Parameter dicts of every grid point; the first axis varies fastest.

    Returns
    -------
    list of dict
        ``{name: value}`` per point, index = position in the list.
    """
    values = grid_values(axes, points)
    out = []
    for flat in range(len(values[0]) ** len(axes)):
        parameters, rest = {}, flat
        for axis, row in zip(axes, values):
            parameters[axis.name] = row[rest % len(row)]
            rest //= len(row)
        out.append(parameters)
    return out


def _set_text(name: str, value) -> str:
    """``name=value`` that ``--set`` parses back to exactly ``value``."""
    if isinstance(value, float):
        return f'{name}={value!r}'
    return f'{name}={value}'


def _settling_time(t, force, band=SETTLE_BAND, final_fraction=0.1) -> float | None:
    """First time after which the contact force stays within ``band`` of its final value.

    Parameters
    ----------
    t, force : ndarray
        Time [s] and contact force [N].
    band : float
        Relative half-width of the band around the mean of the final ``final_fraction``.

    Returns
    -------
    float or None
        [s]; None when the final force is zero (no contact at the end) or never settles.
    """
    n = t.size
    final = force[n - max(1, int(n * final_fraction)):]
    level = float(np.mean(final))
    if not (math.isfinite(level) and level > 0.0):
        return None
    outside = np.nonzero(~(np.abs(force - level) <= band * level))[0]
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == n - 1:
        return None
    return float(t[outside[-1] + 1])


def _evaluate_point(scenario, parameters, duration=None, params_file=None) -> dict:
    """Run one grid point and reduce it to its record.

    Parameters
    ----------
    scenario : Scenario
    parameters : dict
        ``{name: value}`` overrides, applied as ``--set name=value``.
    duration : float, optional
        Simulated duration [s].
    params_file : path, optional

    Returns
    -------
    dict
        ``parameters``, ``status`` (``'ok'`` or ``'refused'``), ``reason``, and for ``'ok'``
        ``exit_code`` plus the keys of :func:`.metrics.summarize`, ``peak_force_n`` [N],
        ``settling_time_s`` [s], and for every point ``linear_spectral_radius``, the linear
        sampled loop's verdict (:func:`.simulated_sweep_linear.linear_spectral_radius`; None where
        it has none). JSON-ready: non-finite values are None.
    """
    sets = [_set_text(name, value) for name, value in parameters.items()]
    record: dict = {'parameters': dict(parameters)}
    resolved = None
    try:
        # The route of run_fast(..., reuse_designs=True), resolved once for the run and the
        # linear verdict.
        resolved = resolve_run(scenario, sets, params_file, duration, check_design=False,
                               with_text=False)
        result = run_resolved_point(resolved, reuse_designs=True)
    except (ParameterError, DesignError, ScenarioError, PlantDiverged, ValueError,
            TypeError) as error:
        record.update(status=PointStatus.REFUSED.value, reason=' '.join(str(error).split()))
        record['linear_spectral_radius'] = None if resolved is None else \
            resolved_linear_radius(resolved)
        return record
    run = result.run
    summary = summarize(run)
    record.update(status=PointStatus.OK.value, reason=result.reason, exit_code=result.exit_code)
    record.update(json_ready(summary))
    record['peak_force_n'] = json_ready(float(np.max(run.force)))
    record['settling_time_s'] = _settling_time(run.t, run.force)
    record['refused_commands'] = run.metadata['refused_commands']
    record['linear_spectral_radius'] = resolved_linear_radius(resolved)
    return record


def _evaluate_chunk(scenario, chunk, duration=None, params_file=None) -> list:
    """Records of ``chunk`` = [(index, parameters), ...], each with its ``index``."""
    one_blas_thread()  # a Dask worker may not have done it
    out = []
    for index, parameters in chunk:
        record = {'index': int(index)}
        record.update(_evaluate_point(scenario, parameters, duration, params_file))
        out.append(record)
    return out


@dataclass
class SimSweep:
    """Definition of a sweep (what ``sweep.json`` stores).

    Attributes
    ----------
    scenario : Scenario
    axes : tuple of Axis
    points : int
        Requested total; the grid holds ``len(grid_points(axes, points))``.
    duration : float or None
        Simulated duration per point [s] (None: the scenario's).
    params_file : str or None
    """

    scenario: Scenario
    axes: tuple
    points: int
    duration: float | None = None
    params_file: str | None = None

    def __post_init__(self):
        if not isinstance(self.scenario, Scenario):
            raise TypeError(f'scenario must be a Scenario, found '
                            f'{type(self.scenario).__name__}')
        self.axes = tuple(self.axes)
        if not self.axes or not all(isinstance(a, Axis) for a in self.axes):
            raise TypeError('axes must be a non-empty sequence of Axis')
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            raise ParameterError(f'--axis names must differ, found {names}')
        if self.duration is not None:
            self.duration = float(self.duration)
            if not (math.isfinite(self.duration) and self.duration > 0.0):
                raise ParameterError(f'--duration must be finite and > 0 [s], found '
                                     f'{self.duration!r}')
        # Refuse a bad grid (points, axes) before anything runs.
        grid_values(self.axes, self.points)
        # The duration applied once: a point then only re-validates the scenario when it
        # overrides a plant parameter (the same effective scenario as batch's either way).
        self.run_scenario = resolve_run(self.scenario, (), None, self.duration,
                                        check_design=False).scenario

    def describe(self) -> str:
        """The grid in words: the axes, their values and the number of points."""
        m = _per_axis(self.points, len(self.axes))
        values = grid_values(self.axes, self.points)
        parts = [f'{axis.name} {m} value{"s" if m > 1 else ""} '
                 + (f'{row[0]:g}' if m == 1 else f'{row[0]:g} to {row[-1]:g}')
                 + (' (log)' if axis.log and m > 1 else '')
                 for axis, row in zip(self.axes, values)]
        total = m ** len(self.axes)
        note = '' if total == self.points else \
            f' (--points {self.points} rounded down to a whole grid)'
        return f'grid of {total} points{note}: ' + ' x '.join(parts)

    def to_dict(self) -> dict:
        """JSON-ready definition; equal dicts mean the same sweep."""
        text = self.scenario.raw_text or json.dumps(json_ready(self.scenario.document),
                                                    sort_keys=True)
        return {'scenario': self.scenario.source, 'scenario_name': self.scenario.name,
                'scenario_sha256': hashlib.sha256(text.encode()).hexdigest(),
                'axes': [a.to_text() for a in self.axes], 'points': self.points,
                'grid_points': _per_axis(self.points, len(self.axes)) ** len(self.axes),
                'duration_s': self.duration,
                'params_file': None if self.params_file is None else str(self.params_file)}


def _line_records(path):
    """The lines of a results file: ``(number, bytes, record or None)``, in order.

    ``record`` is None for a line that is not a JSON object in UTF-8 (damaged); the last
    line may lack its newline (a write cut short).
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    except OSError as error:
        raise SweepFileError(f'{path}: cannot read ({error.strerror})') from None
    out = []
    for number, line in enumerate(data.splitlines(keepends=True), 1):
        try:
            record = json.loads(line.decode('utf-8'))
        except (UnicodeDecodeError, ValueError):
            record = None
        out.append((number, line, record))
    return out


def _check_record(path, number, record, points):
    """A readable line's record, checked against the grid (``points``, None: not checked)."""
    where = f'{path}: line {number}'
    if not isinstance(record, dict):
        raise SweepFileError(f'{where}: expected a point record (a JSON object), found '
                             f'{type(record).__name__}; not a points file of this sweep')
    index = record.get('index')
    if isinstance(index, bool) or not isinstance(index, int):
        raise SweepFileError(f'{where}: expected an integer index, found {index!r}; not a '
                             'points file of this sweep')
    if points is None:
        return index
    if not 0 <= index < len(points):
        raise SweepFileError(f'{where}: index {index} is outside the grid of {len(points)} '
                             'points: the folder holds the points of another sweep')
    if record.get('parameters') != points[index]:
        raise SweepFileError(f'{where}: the parameters of point {index} are '
                             f'{record.get("parameters")!r}, on the grid {points[index]!r}: the '
                             'folder holds the points of another sweep')
    return index


def read_results(folder: str | Path, points: list[dict[str, Any]] | None = None,
                 skipped: list[Any] | None = None) -> dict[int, dict[str, Any]]:
    """Records in ``folder/points.jsonl`` by index.

    Parameters
    ----------
    folder : path
    points : list of dict, optional
        The sweep's grid (:func:`grid_points`): each record's index and parameters must be
        the grid's.
    skipped : list, optional
        Gets the numbers of the lines that are not readable records (damaged: not UTF-8,
        not JSON, cut short); their points are computed again on resume.

    Returns
    -------
    dict
        index -> record (for an index given twice, the later record).

    Raises
    ------
    SweepFileError
        A readable line that is no record of this sweep (no integer index, an index or
        parameters not the grid's), naming the file and the line.
    """
    path = Path(folder) / RESULTS_FILE
    records: dict[int, dict[str, Any]] = {}
    for number, _, record in _line_records(path):
        if record is None:
            if skipped is not None:
                skipped.append(number)
            continue
        records[_check_record(path, number, record, points)] = record
    return records


def _repair_tail(path):
    """A last line without its newline: given one if it is a record, else cut off."""
    lines = _line_records(path)
    if not lines or lines[-1][1].endswith(b'\n'):
        return
    number, line, record = lines[-1]
    with open(path, 'r+b') as stream:
        if record is None:  # a write cut short: its point is computed again
            stream.truncate(sum(len(entry[1]) for entry in lines[:-1]))
        else:
            stream.seek(0, os.SEEK_END)
            stream.write(b'\n')


def read_definition(folder: str | Path) -> dict[str, Any]:
    """The sweep definition in ``folder/sweep.json``, checked.

    Raises
    ------
    SweepFileError
        The file is missing, not UTF-8 JSON, or not a sweep definition (naming the key).
    """
    path = Path(folder) / SPEC_FILE
    try:
        text = path.read_bytes().decode('utf-8')
        definition = json.loads(text)
    except FileNotFoundError:
        raise SweepFileError(f'{folder}: no {SPEC_FILE} there: not a sweep folder') from None
    except OSError as error:
        raise SweepFileError(f'{path}: cannot read ({error.strerror})') from None
    except UnicodeDecodeError as error:
        raise SweepFileError(f'{path}: not UTF-8 text (byte {error.start})') from None
    except json.JSONDecodeError as error:
        raise SweepFileError(f'{path}: not valid JSON (line {error.lineno}, column '
                             f'{error.colno}: {error.msg})') from None
    if not isinstance(definition, dict):
        raise SweepFileError(f'{path}: not a sweep definition: expected a JSON object, found '
                             f'{type(definition).__name__}')
    rules = {'scenario': (str,), 'axes': (list,), 'points': (int,),
             'duration_s': (int, float, type(None)), 'params_file': (str, type(None))}
    for key, kinds in rules.items():
        if key not in definition:
            raise SweepFileError(f'{path}: not a sweep definition: {key!r} missing')
        value = definition[key]
        if isinstance(value, bool) or not isinstance(value, kinds):
            raise SweepFileError(f'{path}: {key}: {value!r} is not a valid value')
    if not all(isinstance(text, str) for text in definition['axes']) or \
            not definition['axes'] or definition['points'] < 1:
        raise SweepFileError(f'{path}: axes and points: expected a list of NAME=LOW:HIGH '
                             f'texts and an integer >= 1, found {definition["axes"]!r} and '
                             f'{definition["points"]!r}')
    return definition


def check_sweep_output(output: str | Path) -> None:
    """Refuse an output that is a file, or a folder holding other files than a sweep's.

    Raises
    ------
    OutputError
        Before anything is written.
    """
    output = Path(output)
    if output.exists() and not output.is_dir():
        raise OutputError(f'--output {output}: exists and is not a folder')
    if output.is_dir() and any(output.iterdir()) and not (output / SPEC_FILE).exists():
        raise OutputError(f'--output {output}: holds files and no {SPEC_FILE}: a sweep '
                          'writes into a new or empty folder, or completes its own (give a new '
                          'folder)')


def _prepare(sweep, output, points, notice=None):
    """Create or check the output folder; return the indices still to compute."""
    output = Path(output)
    check_sweep_output(output)
    definition = sweep.to_dict()
    if (output / SPEC_FILE).exists():
        existing = read_definition(output)
        if existing != definition:
            changed = sorted(k for k in definition if existing.get(k) != definition[k])
            raise ParameterError(f'{output}: holds a different sweep (differs in '
                                 f'{", ".join(changed)}); use another --output')
    else:
        try:
            output.mkdir(parents=True, exist_ok=True)
            (output / SPEC_FILE).write_text(json.dumps(definition, indent=2) + '\n')
        except OSError as error:
            raise OutputError(f'--output {output}: cannot write ({error.strerror})') from None
    path = output / RESULTS_FILE
    skipped = []
    done = set(read_results(output, points, skipped))
    _repair_tail(path)
    if skipped and notice is not None:
        notice(f'{path}: line{"s" if len(skipped) > 1 else ""} '
               f'{", ".join(str(n) for n in skipped)} skipped (not a readable record); every '
               'other record is kept and the points of those lines are computed again')
    return done


_WORKER: dict = {}


def _init_worker(scenario, duration, params_file):
    one_blas_thread()
    _WORKER['args'] = (scenario, duration, params_file)


def _pool_chunk(chunk):
    scenario, duration, params_file = _WORKER['args']
    return _evaluate_chunk(scenario, chunk, duration, params_file)


def _local_results(sweep, chunks, workers):
    """Chunks' records in order, from ``workers`` local processes (1: this process)."""
    if workers == 1:
        for chunk in chunks:
            yield _evaluate_chunk(sweep.run_scenario, chunk, None, sweep.params_file)
        return
    # Not multiprocessing.Pool: its terminate waits without a bound on its workers, and a
    # worker with the command's Python SIGTERM handler could outlive the SIGTERM (a finished
    # sweep hung there before writing its tables, bench/README.md); see workers.ordered_map.
    yield from ordered_map(_pool_chunk, chunks, workers, initializer=_init_worker,
                           initargs=(sweep.run_scenario, None, sweep.params_file))


def connect_scheduler(scheduler: str, timeout_s: float = CONNECT_TIMEOUT_S) -> Any:
    """A Dask client of the scheduler at ``scheduler``, or a refusal within ``timeout_s``.

    The connection is made in a thread of its own: a service that is not a Dask scheduler
    may answer garbage (the client then fails) or nothing (an HTTP server waits for a
    request: the client would wait for ever).

    Raises
    ------
    InputError
        Naming the address and what went wrong, after at most ``timeout_s`` [s].
    """
    import threading

    outcome = {}

    def connect():
        try:
            from distributed import Client
            outcome['client'] = Client(scheduler, timeout=f'{timeout_s}s')
        except BaseException as error:  # anything a foreign service makes the client raise
            outcome['error'] = error
    thread = threading.Thread(target=connect, name='flexlink-dask-connect', daemon=True)
    thread.start()
    thread.join(timeout_s + 1.0)
    if 'client' in outcome:
        return outcome['client']
    if thread.is_alive():
        raise InputError(f'--scheduler {scheduler}: no Dask scheduler answered within '
                         f'{timeout_s:g} s (is it a Dask scheduler address?)')
    error = outcome.get('error')
    reason = ' '.join(str(error).split()) or type(error).__name__
    raise InputError(f'--scheduler {scheduler}: not a reachable Dask scheduler ({reason})')


def _dask_results(sweep, chunks, client, window, attempts=4):
    """Chunks' records in order, as tasks on the Dask cluster of ``client``.

    At most ``window`` chunks are in flight. A chunk whose task failed for a reason outside
    the computation (its worker died: the scheduler reruns such tasks itself, up to its
    ``allowed-failures``; after that, or on a lost connection, the chunk is submitted again
    here) is retried up to ``attempts`` times. A task the scheduler cancels for lost
    dependencies (the workers that held the scattered scenario were lost) is submitted again
    on the scenario scattered anew, once per loss. The client is closed at the end.
    """
    with client:
        scattered = [client.scatter(sweep.run_scenario, broadcast=True)]
        pending = []
        chunks = iter(chunks)

        def submit(chunk):
            # pure=False: every chunk is its own task, never merged with an equal one.
            scenario = scattered[-1]
            return client.submit(_evaluate_chunk, scenario, chunk, None, sweep.params_file,
                                 pure=False), scenario

        def fill():
            while len(pending) < window:
                chunk = next(chunks, None)
                if chunk is None:
                    return
                pending.append([chunk, *submit(chunk), 1])

        fill()
        while pending:
            entry = pending[0]
            chunk, future, scenario, tried = entry
            try:
                records = future.result()
            except (ParameterError, DesignError, ScenarioError, PlantDiverged):
                raise  # a failure of the computation itself: the same everywhere
            except Exception as error:  # a lost worker or connection
                if tried >= attempts:
                    raise RuntimeError(f'chunk of points {chunk[0][0]}..{chunk[-1][0]} failed '
                                       f'{tried} times on the cluster: {error}') from error
                if isinstance(error, CancelledError) and scenario is scattered[-1]:
                    # Cancelled for lost dependencies: the scattered scenario is gone with
                    # its workers, and every task on it fails the same way.
                    scattered.append(client.scatter(sweep.run_scenario, broadcast=True))
                entry[1], entry[2] = submit(chunk)
                entry[3] = tried + 1
                continue
            future.release()
            pending.pop(0)
            fill()
            yield records


def run_simsweep(sweep: SimSweep, output: str | Path, workers: int | None = None,
                 scheduler: str | None = None, chunk_size: int | None = None,
                 progress: Callable[..., object] | None = None,
                 notice: Callable[[str], None] | None = None,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S) -> tuple[int, int]:
    """Compute the sweep's missing points into ``output``.

    Parameters
    ----------
    sweep : SimSweep
    output : path
        Output folder; holds ``sweep.json`` and ``points.jsonl`` (appended as chunks finish).
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``; 1 runs in this process). Ignored
        with ``scheduler``.
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:port``); the chunks run as its tasks.
    chunk_size : int, optional
        Points per task (default: about 8 tasks per worker, at most 50 points).
    progress : callable, optional
        ``progress(done, total, elapsed_s)`` after each chunk (points of this call).
    notice : callable, optional
        ``notice(text)`` for what the caller should say once the folder is checked: the grid
        (:meth:`SimSweep.describe`), lines of ``points.jsonl`` skipped.
    connect_timeout_s : float
        Wall time the scheduler has to answer [s] (:func:`connect_scheduler`).

    Returns
    -------
    (int, int)
        Points computed now, points in the grid.
    """
    if not isinstance(sweep, SimSweep):
        raise TypeError(f'sweep must be a SimSweep, found {type(sweep).__name__}')
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ParameterError(f'--workers must be an integer >= 1, found {workers!r}')
    points = grid_points(sweep.axes, sweep.points)
    check_sweep_output(output)
    # The scheduler answers before anything is written; a local pool needs no check.
    client = connect_scheduler(scheduler, connect_timeout_s) if scheduler is not None else None
    try:
        done = _prepare(sweep, output, points, notice)
    except BaseException:
        if client is not None:
            client.close()
        raise
    missing = [(i, p) for i, p in enumerate(points) if i not in done]
    if notice is not None:
        notice(sweep.describe())
    if missing and client is None:
        # Compiled (once per environment) or loaded here, before the workers fork: they
        # inherit it instead of each compiling or loading it.
        prepare_compiled(notice)
    if chunk_size is None:
        chunk_size = max(1, min(50, len(missing) // (8 * workers) or 1))
    chunks = [missing[i:i + chunk_size] for i in range(0, len(missing), chunk_size)]
    if client is not None:
        results = _dask_results(sweep, chunks, client, window=max(4, 2 * workers))
    else:
        results = _local_results(sweep, chunks, min(workers, max(1, len(chunks))))
    started = time.perf_counter()
    count = 0
    with open(Path(output) / RESULTS_FILE, 'a') as stream:
        for records in results:
            for record in records:
                stream.write(json.dumps(record, allow_nan=False) + '\n')
            stream.flush()
            count += len(records)
            if progress is not None:
                progress(count, len(missing), time.perf_counter() - started)
    return count, len(points)

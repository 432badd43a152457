"""Run folders: where a run's outputs go, its status, and the one summary writer (no rclpy).

A run folder (``runs/<timestamp>_<scenario>[_batch]`` or ``--output``) is created before the
run starts, never reused, and holds ``status.json`` from its first moment: what the run is
doing or how it ended (``running``, ``complete``, ``failed``, ``interrupted``), the exit
code, the reason and the simulated time reached. A folder whose status is not ``complete``
never looks complete. ``summary.json`` has one writer, :func:`write_summary`, and one
schema: the metrics and verdicts of
:func:`.metrics.summarize`, the run's set-up, the claims, and
the run's ``exit_code``, ``end_reason``, ``engine`` and ``wall_time_s``;
non-finite numbers are written as ``null`` (valid JSON).
"""

from datetime import datetime
from enum import Enum
import json
import math
import os
from pathlib import Path
from typing import Any

from flexlink_msgs_py.errors import OutputError

__all__ = ['check_output', 'create_run_folder', 'RunState', 'RunStatus', 'write_summary',
           'read_status', 'json_ready', 'STATUS_FILE', 'SUMMARY_FILE']

STATUS_FILE = 'status.json'
SUMMARY_FILE = 'summary.json'


def json_ready(value: Any) -> Any:
    """``value`` with NumPy types made plain and non-finite floats as None (JSON null)."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if hasattr(value, 'tolist'):
        return json_ready(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    return str(value)


def _write_json(path, document):
    """Write ``document`` to ``path`` atomically (a temporary file, then a rename).

    On a full disk the temporary file cannot be written; an existing file is then rewritten
    in place, in the space it holds (a status of a few hundred bytes fits in the block it has):
    a run that filled the disk still records how it ended.
    """
    path = Path(path)
    text = json.dumps(json_ready(document), indent=2, allow_nan=False) + '\n'
    tmp = path.with_name(f'.{path.name}.tmp')
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass
        if not path.is_file():
            raise
        with open(path, 'r+') as stream:
            stream.write(text)
            stream.truncate()


def _nearest_existing(path):
    path = Path(os.path.abspath(path))
    while not path.exists():
        path = path.parent
    return path


def check_output(output: str | None, explicit_single: bool) -> None:
    """Refuse an output location that cannot hold a new run folder, before anything starts.

    Parameters
    ----------
    output : str or None
        ``--output``, or None for ``runs/``.
    explicit_single : bool
        True when ``output`` is the run folder itself (one scenario), False when run folders
        are created inside it.

    Raises
    ------
    OutputError
        Naming the path and the reason.
    """
    target = Path(output) if output else Path('runs')
    label = f'--output {target}' if output else f'{target}'
    if target.exists() and not target.is_dir():
        raise OutputError(f'{label}: exists and is not a folder')
    if explicit_single and target.is_dir() and any(target.iterdir()):
        raise OutputError(f'{label}: exists and is not empty; a run is never overwritten '
                          '(give a new folder)')
    ancestor = _nearest_existing(target)
    if not ancestor.is_dir():
        raise OutputError(f'{label}: {ancestor} is not a folder')
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(f'{label}: cannot create folders in {ancestor} (permission denied)')


def create_run_folder(output: str | None, name: str, explicit_single: bool, suffix: str = ''
                      ) -> Path:
    """Create a new, empty run folder and return it.

    With ``explicit_single`` the folder is ``output`` itself (created, or existing and
    empty); otherwise ``<output or runs>/<timestamp>_<name><suffix>``, with ``-2``, ``-3``, ...
    appended when another job created that name first (never shared).

    Raises
    ------
    OutputError
        When the folder cannot be created.
    """
    try:
        if explicit_single:
            folder = Path(output)  # type: ignore[arg-type]  # given with explicit_single
            folder.mkdir(parents=True, exist_ok=True)
            if any(folder.iterdir()):
                raise OutputError(f'--output {folder}: exists and is not empty; a run is never '
                                  'overwritten (give a new folder)')
            return folder
        base = Path(output) if output else Path('runs')
        base.mkdir(parents=True, exist_ok=True)
        stem = f'{datetime.now():%Y%m%d-%H%M%S}_{name}{suffix}'
        for index in range(1, 1000):
            folder = base / (stem if index == 1 else f'{stem}-{index}')
            try:
                folder.mkdir()
            except FileExistsError:
                continue
            return folder
        raise OutputError(f'{base}: no free run folder name for {stem}')
    except OSError as error:
        raise OutputError(f'{output or "runs"}: cannot create the run folder '
                          f'({error.strerror})') from None


class RunState(str, Enum):
    """The ``state`` of ``status.json`` (its value is the text written)."""

    RUNNING = 'running'
    COMPLETE = 'complete'
    FAILED = 'failed'
    INTERRUPTED = 'interrupted'


class RunStatus:
    """``status.json`` of a run folder, written at every change of state.

    Parameters
    ----------
    folder : Path
    scenario : str
        The scenario's name.
    engine : str
        ``ros`` or ``batch``.
    duration_s : float
        Simulated duration asked for [s].
    """

    def __init__(self, folder: str | Path, scenario: str, engine: str, duration_s: float) -> None:
        self.path = Path(folder) / STATUS_FILE
        self.document: dict[str, Any] = {
            'state': RunState.RUNNING.value, 'scenario': scenario, 'engine': engine,
            'duration_s': duration_s, 'simulated_s': 0.0, 'exit_code': None, 'end_reason': '',
            'started': datetime.now().isoformat(timespec='seconds')}
        self._write()

    def _write(self):
        try:
            _write_json(self.path, self.document)
        except OSError:
            pass  # a full disk must not hide the run's own outcome; the caller reports it

    def finish(self, state: RunState, exit_code: int, end_reason: str,
               simulated_s: float | None = None, wall_time_s: float | None = None) -> None:
        """Record how the run ended.

        Parameters
        ----------
        state : RunState
            :attr:`~RunState.COMPLETE`, :attr:`~RunState.FAILED` or
            :attr:`~RunState.INTERRUPTED`.
        exit_code : int
        end_reason : str
        simulated_s : float, optional
            Simulated time reached [s].
        wall_time_s : float, optional
            Wall time of the simulation [s] (``flexlink analyze`` of the bag keeps it).
        """
        if state not in (RunState.COMPLETE, RunState.FAILED, RunState.INTERRUPTED):
            raise ValueError('state must be RunState.COMPLETE, FAILED or INTERRUPTED, '
                             f'found {state!r}')
        self.document.update(state=RunState(state).value, exit_code=exit_code,
                             end_reason=end_reason,
                             ended=datetime.now().isoformat(timespec='seconds'))
        if simulated_s is not None:
            self.document['simulated_s'] = float(simulated_s)
        if wall_time_s is not None:
            self.document['wall_time_s'] = float(wall_time_s)
        self._write()


def read_status(folder: str | Path) -> dict[str, Any]:
    """The ``status.json`` of ``folder`` as a dict, or {} when there is none (or it is bad)."""
    try:
        document = json.loads((Path(folder) / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return document if isinstance(document, dict) else {}


def write_summary(folder: Path, summary: dict[str, Any], claims: list[dict[str, Any]],
                  exit_code: int | None, end_reason: str, engine: str,
                  wall_time_s: float | None = None, batch_engine: str | None = None,
                  batch_engine_fallback: str | None = None) -> dict[str, Any]:
    """Write ``summary.json`` of a run (the only writer) and return the document.

    Parameters
    ----------
    folder : Path
    summary : dict
        From :func:`~flexlink_impedance_controller.analysis.metrics.summarize` (with the run's
        ``setup``, :func:`~flexlink_impedance_controller.runs.data.run_setup`).
    claims : list of dict
        From :func:`~flexlink_impedance_controller.analysis.claims.claims`.
    exit_code : int or None
        The run's exit code (None when unknown, for a bag without a run folder).
    end_reason : str
    engine : str
        ``ros`` or ``batch``.
    wall_time_s : float, optional
    batch_engine : str, optional
        For a batch run, the engine that made it (``compiled`` or ``reference``, see
        :class:`~flexlink_impedance_controller.runs.engines.Engine`): the key ``batch_engine``.
    batch_engine_fallback : str, optional
        Why the reference engine ran where the compiled one was asked for (the key
        ``batch_engine_fallback``, written with ``batch_engine``).

    Returns
    -------
    dict
        The document written (JSON-ready: non-finite numbers as None).
    """
    document = dict(summary)
    document.update(claims=claims, exit_code=exit_code, end_reason=end_reason, engine=engine,
                    wall_time_s=wall_time_s)
    if batch_engine is not None:
        document.update(batch_engine=batch_engine, batch_engine_fallback=batch_engine_fallback)
    document = json_ready(document)
    _write_json(Path(folder) / SUMMARY_FILE, document)
    return document

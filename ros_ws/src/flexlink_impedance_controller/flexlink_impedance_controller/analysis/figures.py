"""Figures of runs like the paper's figures 3-20, drawn with matplotlib's Agg canvas (no rclpy).

Drawn on a :class:`matplotlib.figure.Figure` with its own Agg canvas (no pyplot, no global
backend change), so this module is safe to import from nodes and tests.
"""

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from flexlink_impedance_controller.runs.data import contact_setup, RunData
from flexlink_impedance_controller.runs.units import UNITS
from flexlink_impedance_controller.analysis.views import PLOT_SERIES

__all__ = ['FIGURE_QUANTITIES', 'write_figures', 'write_overlay', 'with_gaps', 'draw_series']

#: (attribute or mode, y label, file stem, title) of the per-quantity figures. The modal
#: coordinates of the mass-normalised modes are in m kg^0.5 (:data:`rundata.UNITS`).
FIGURE_QUANTITIES = (
    ('theta', f'theta [{UNITS["theta"]}]', 'theta', 'Hub angle'),
    ('theta_dot', f'theta_dot [{UNITS["theta_dot"]}]', 'theta_dot', 'Hub angular velocity'),
    ('q_1', f'q_1 [{UNITS["q"]}]', 'q_1', 'Vibration mode I'),
    ('q_2', f'q_2 [{UNITS["q"]}]', 'q_2', 'Vibration mode II'),
    ('x', f'x [{UNITS["x"]}]', 'tip_position', 'Tip position'),
    ('force', f'f [{UNITS["force"]}]', 'contact_force', 'Contact force'),
)


def with_gaps(t: np.ndarray, values: np.ndarray, gaps: Sequence[tuple[float, float]]
              ) -> tuple[np.ndarray, np.ndarray]:
    """``t`` and ``values`` with a NaN sample inside each data gap, so a line breaks there.

    Parameters
    ----------
    t : ndarray
        Sample times [s], increasing.
    values : ndarray
        Samples at ``t`` (any unit).
    gaps : sequence of (float, float)
        ``(after_s, before_s)``: the last sample before and the first after each range whose
        steps are missing [s] (``RunData.metadata['gaps']``); a range with no sample on one of
        its sides (a lost head or tail) breaks nothing.

    Returns
    -------
    (ndarray, ndarray)
        The times and values, with ``(after_s + before_s) / 2, NaN`` inserted after the last
        sample before each gap.
    """
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float)
    where = []
    for start, end in gaps or ():
        index = int(np.searchsorted(t, start, side='right')) - 1
        if 0 <= index < t.size - 1 and t[index + 1] >= end - 1e-12:
            where.append(index + 1)
    if not where:
        return t, values
    where = sorted(set(where))
    middles = [(t[i - 1] + t[i]) / 2.0 for i in where]
    return np.insert(t, where, middles), np.insert(values, where, np.nan)


def _new_figure(rows=1, columns=1, size=(7.0, 3.5)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    figure = Figure(figsize=size, layout='constrained')
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, columns, squeeze=False)
    return figure, axes


def _available(run, quantity):
    try:
        run.series(quantity)
    except KeyError:
        return False
    return True


def _draw(axis, runs, quantity, label_y, title, contact_times, wall=None):
    for label, run in runs.items():
        gaps = run.metadata.get('gaps', [])
        axis.plot(*with_gaps(run.t, run.series(quantity), gaps), label=label or quantity,
                  linewidth=1.0)
        if quantity == 'x' and np.any(np.isfinite(run.x_d)):
            axis.plot(*with_gaps(run.t, run.x_d, gaps), linestyle='--', linewidth=0.8,
                      label=f'x_d {label}'.strip())
    shaded = False
    for run in runs.values():
        t = run.t
        for start, end in run.metadata.get('gaps', []):
            if t[0] <= start and end <= t[-1]:  # between two samples: a hole in the data
                axis.axvspan(start, end, color='0.88', linewidth=0,
                             label=None if shaded else 'no data')
                shaded = True
    if quantity == 'x' and wall is not None and math.isfinite(wall):
        axis.axhline(wall, color='k', linewidth=0.8, linestyle=':', label='wall')
    for index, time in enumerate(contact_times):
        axis.axvline(time, color='tab:red', linewidth=0.8, linestyle='-.',
                     label='contact' if index == 0 else None)
    axis.set_xlabel('t [s]')
    axis.set_ylabel(label_y)
    axis.set_title(title)
    axis.grid(True, linewidth=0.3)
    if axis.get_legend_handles_labels()[0]:
        axis.legend(fontsize='small')


def _contact_times(runs):
    times = []
    for run in runs.values():
        contact = np.flatnonzero(run.force > 0.0)
        if contact.size:
            times.append(float(run.t[contact[0]]))
    return sorted(set(times))


def write_figures(run_dir: str | Path, runs: dict[str, RunData], prefix: str, title_suffix: str
                  ) -> dict[str, Path]:
    """One PNG per quantity of :data:`FIGURE_QUANTITIES` and an overview, for ``runs``.

    Parameters
    ----------
    run_dir : str or path-like
        Output directory (created if missing).
    runs : dict
        label -> RunData, drawn on the same axes.
    prefix, title_suffix : str
        Put before each file stem and after each title; an empty ``title_suffix`` of one run
        whose scenario is known is ``': <scenario name>'``.

    Returns
    -------
    dict
        stem -> path written.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    contact_times = _contact_times(runs)
    walls = [contact_setup(r).wall_position_m for r in runs.values()]
    wall = walls[0] if walls else None
    names = [contact_setup(r).name for r in runs.values()]
    if not title_suffix and len(names) == 1 and names[0]:
        title_suffix = f': {names[0]}'
    paths = {}
    available = [q for q in FIGURE_QUANTITIES
                 if all(_available(r, q[0]) for r in runs.values())]
    for quantity, label_y, stem, title in available:
        figure, axes = _new_figure()
        _draw(axes[0, 0], runs, quantity, label_y, title + title_suffix, contact_times, wall)
        path = run_dir / f'{prefix}{stem}.png'
        figure.savefig(path, dpi=120)
        paths[stem] = path
    figure, axes = _new_figure(3, 2, size=(12.0, 10.0))
    for axis, (quantity, label_y, stem, title) in zip(axes.flat, FIGURE_QUANTITIES):
        if (quantity, label_y, stem, title) in available:
            _draw(axis, runs, quantity, label_y, title, contact_times, wall)
        else:
            axis.text(0.5, 0.5, f'{quantity}: not recorded', ha='center', va='center')
            axis.set_axis_off()
    figure.suptitle('Overview' + title_suffix, fontsize='x-large')
    path = run_dir / f'{prefix}overview.png'
    figure.savefig(path, dpi=100)
    paths['overview'] = path
    return paths


def write_overlay(run_dir: str | Path, runs: dict[Any, RunData]) -> dict[str, Path]:
    """Overlay several runs (case c: two contact stiffnesses) on the same axes.

    Parameters
    ----------
    run_dir : str or path-like
    runs : dict
        label -> RunData, at least one.

    Returns
    -------
    dict
        stem -> path of the ``overlay_*.png`` files written.
    """
    if not isinstance(runs, dict) or not runs:
        raise ValueError('runs must be a non-empty dict label -> RunData')
    for label, run in runs.items():
        if not isinstance(run, RunData):
            raise TypeError(f'runs[{label!r}] must be RunData, found {type(run).__name__}')
    return write_figures(run_dir, {str(k): v for k, v in runs.items()}, 'overlay_',
                         ' (' + ', '.join(str(k) for k in runs) + ')')


def _series_spec(name):
    if name in PLOT_SERIES:
        return PLOT_SERIES[name]
    index = name[1:]
    return (f'q_{index}', f'q_{index} [{UNITS["q"]}]', f'Vibration mode {index}')


def draw_series(run: RunData, names: Sequence[str], title: str = '', figure: Any = None) -> Any:
    """One panel per series of ``run``, stacked on a shared time axis; return the figure.

    Parameters
    ----------
    run : RunData
    names : sequence of str
        Series of :func:`.views.plot_series_names` (``tip``, ``force``, ``u``, ``q1``, ...).
    title : str
        The figure's title (the scenario's name is added when the run knows it).
    figure : matplotlib.figure.Figure, optional
        Drawn into (a pyplot window's figure); default a new one on an Agg canvas.

    Raises
    ------
    KeyError
        When the run has no such series (a mode index beyond its modes).
    """
    quantities = [_series_spec(name) for name in names]
    for quantity, _, _ in quantities:
        run.series(quantity)  # a mode the run does not have: KeyError before drawing
    if figure is None:
        figure, axes = _new_figure(len(names), 1, size=(8.0, 2.4 * len(names) + 0.8))
        axes = axes[:, 0]
    else:
        figure.set_layout_engine('constrained')
        axes = figure.subplots(len(names), 1, squeeze=False, sharex=True)[:, 0]
    setup = contact_setup(run)
    contact_times = _contact_times({'': run})
    for axis, (quantity, label_y, panel_title) in zip(axes, quantities):
        _draw(axis, {'': run}, quantity, label_y, panel_title, contact_times,
              setup.wall_position_m)
    for axis in axes[:-1]:
        axis.set_xlabel('')
    name = setup.name
    figure.suptitle(': '.join(part for part in (title, name) if part) or 'Run')
    return figure

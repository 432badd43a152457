"""Figures of runs like the paper's figures 3-20, drawn with matplotlib's Agg canvas (no rclpy).

Drawn on a :class:`matplotlib.figure.Figure` with its own Agg canvas (no pyplot, no global
backend change), so this module is safe to import from nodes and tests.
"""

import math
from pathlib import Path

import numpy as np

from .rundata import contact_setup, RunData

__all__ = ['FIGURE_QUANTITIES', 'write_figures', 'write_overlay']

#: (attribute or mode, y label, file stem, title) of the per-quantity figures.
FIGURE_QUANTITIES = (
    ('theta', 'theta [rad]', 'theta', 'Hub angle'),
    ('theta_dot', 'theta_dot [rad/s]', 'theta_dot', 'Hub angular velocity'),
    ('q_1', 'q_1 [modal]', 'q_1', 'Vibration mode I'),
    ('q_2', 'q_2 [modal]', 'q_2', 'Vibration mode II'),
    ('x', 'x [m]', 'tip_position', 'Tip position'),
    ('force', 'f [N]', 'contact_force', 'Contact force'),
)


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
        axis.plot(run.t, run.series(quantity), label=label or quantity, linewidth=1.0)
        if quantity == 'x' and np.any(np.isfinite(run.x_d)):
            axis.plot(run.t, run.x_d, linestyle='--', linewidth=0.8,
                      label=f'x_d {label}'.strip())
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


def write_figures(run_dir, runs: dict, prefix: str, title_suffix: str) -> dict:
    """One PNG per quantity of :data:`FIGURE_QUANTITIES` and an overview, for ``runs``.

    Parameters
    ----------
    run_dir : str or path-like
        Output directory (created if missing).
    runs : dict
        label -> RunData, drawn on the same axes.
    prefix, title_suffix : str
        Put before each file stem and after each title.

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
    figure.suptitle('Overview' + title_suffix)
    path = run_dir / f'{prefix}overview.png'
    figure.savefig(path, dpi=100)
    paths['overview'] = path
    return paths


def write_overlay(run_dir, runs: dict) -> dict:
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

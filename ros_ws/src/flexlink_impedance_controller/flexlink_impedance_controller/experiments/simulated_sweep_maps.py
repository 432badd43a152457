"""Outputs of a full-scenario sweep: the CSV table, the maps and the linear boundary (no rclpy).

The records are those of :func:`.simulated_sweep.read_results`. Each carries the linear sampled
loop's spectral radius at its point (:mod:`.simulated_sweep_linear`), so that the maps show where
the linear analysis puts the stability boundary (:func:`linear_boundary`).
"""

from pathlib import Path
from typing import Any

import numpy as np

from flexlink_impedance_controller.experiments.simulated_sweep import (
    grid_values, PointStatus, SimSweep)
from flexlink_impedance_controller.experiments.simulated_sweep_linear import LINEAR_AXES
from flexlink_impedance_controller.analysis.verdicts import SEVERITY

__all__ = ['CSV_KEYS', 'MAP_QUANTITIES', 'STABILITY_LEVELS', 'write_points_csv',
           'linear_boundary', 'write_maps', 'maps_figure']

#: Summary values shown in the maps: (key, title).
MAP_QUANTITIES = (('separations', 'separations after the first contact'),
                  ('peak_force_n', 'peak contact force [N]'),
                  ('settling_time_s', 'force settling time (5 %) [s]'),
                  ('stability', 'verdict (docs/analysis.md)'))
#: Columns of the CSV table after the index and the axes.
CSV_KEYS = ('status', 'exit_code', 'separations', 'contact_time_s', 'final_force_n',
            'peak_force_n', 'settling_time_s', 'max_abs_command', 'refused_commands', 'stable',
            'stability', 'settled', 'q1_decay_rate_per_s', 'linear_spectral_radius', 'reason')
#: The verdicts of the ``stability`` map in colour order, and their colours.
STABILITY_LEVELS = tuple(v.value for v in SEVERITY)
STABILITY_COLOURS = ('#1a9850', '#abd9e9', '#fdae61', '#d73027', '#67001f')


def _map_value(key, value):
    """A record's value as a number on a map (a verdict by its level)."""
    if key == 'stability':
        return float(STABILITY_LEVELS.index(value)) if value in STABILITY_LEVELS else np.nan
    return float(value)


def write_points_csv(sweep: SimSweep, records: dict[int, dict[str, Any]], path: str | Path
                     ) -> None:
    """One row per grid point: index, the axes' values, then ``CSV_KEYS``."""
    names = [a.name for a in sweep.axes]
    with open(path, 'w') as stream:
        stream.write(','.join(['index'] + names + list(CSV_KEYS)) + '\n')
        for index in sorted(records):
            record = records[index]
            cells = [str(index)] + [repr(record['parameters'][n]) for n in names]
            for key in CSV_KEYS:
                value = record.get(key)
                if key == 'reason':
                    cells.append('"' + str(value or '').replace('"', "'") + '"')
                elif value is None:
                    cells.append('')
                elif isinstance(value, bool):
                    cells.append(str(int(value)))
                else:
                    cells.append(str(value))
            stream.write(','.join(cells) + '\n')


def _plane(sweep, records, key, statuses=(PointStatus.OK,)):
    """``key`` over the first two axes (the others at their first value), NaN if absent.

    Only records whose status is in ``statuses`` count (None: every record).
    """
    values = grid_values(sweep.axes, sweep.points)
    m = len(values[0])
    plane = np.full((m, m), np.nan)
    for j in range(m):
        for i in range(m):
            record = records.get(i + m * j)
            if record is None or (statuses is not None
                                  and record.get('status') not in statuses):
                continue
            value = record.get(key)
            if value is not None:
                plane[j, i] = _map_value(key, value)
    return np.array(values[0], dtype=float), np.array(values[1], dtype=float), plane


def linear_boundary(sweep: SimSweep, records: dict[int, dict[str, Any]]) -> np.ndarray | None:
    """The points' linear spectral radius over the first two axes (others at their first).

    Each record carries its ``linear_spectral_radius``
    (:func:`.simulated_sweep_linear.linear_spectral_radius`), computed with the point's run.

    Returns
    -------
    ndarray, shape (m, m), or None
        NaN where a point has no radius; None when the grid has fewer than two axes, when
        one of the first two is not in ``LINEAR_AXES`` (the radius does not follow it), or
        when no point has a radius (a wall with a damper).
    """
    if len(sweep.axes) < 2 or not all(a.name in LINEAR_AXES or a.spec in a.own
                                      for a in sweep.axes[:2]):  # a law's own: the law's
        return None
    rho = _plane(sweep, records, 'linear_spectral_radius', statuses=None)[2]
    return rho if np.any(np.isfinite(rho)) else None


def write_maps(sweep: SimSweep, records: dict[int, dict[str, Any]], path: str | Path,
               boundary: np.ndarray | None = None) -> None:
    """PNG of :func:`maps_figure` (the same parameters) to ``path``."""
    maps_figure(sweep, records, boundary).savefig(path, dpi=100)


def maps_figure(sweep: SimSweep, records: dict[int, dict[str, Any]],
                boundary: np.ndarray | None = None) -> Any:
    """Maps of ``MAP_QUANTITIES`` over the first two axes (a line plot for one axis).

    Parameters
    ----------
    boundary : ndarray, optional
        Linear spectral radius over the first two axes (:func:`linear_boundary`); its level 1
        is drawn on every panel.

    Notes
    -----
    Every axis is labelled with its parameter's unit (from the parameter tables) and every
    colour bar with its quantity's; the verdict panel has a legend of its discrete levels, not
    a colour bar. Refused points (a design or a command refused: no run) are grey and points
    that ran but have no value there (a force that never settled) light grey, both in the
    legend.
    """
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    from flexlink_plant.params import PLANT_SPECS
    from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS

    units = {spec.name: spec.unit for spec in PLANT_SPECS + CONTROLLER_NODE_SPECS}
    units.update({axis.name: axis.spec.unit for axis in sweep.axes})  # a law's own too

    def axis_label(name):
        unit = units.get(name) or '-'
        return f'{name} [{unit}]'

    refused_colour, empty_colour = '0.45', '0.85'
    figure = Figure(figsize=(13.0, 9.5), layout='constrained')
    FigureCanvasAgg(figure)
    grid = figure.subplots(2, 2, squeeze=False)
    names = [a.name for a in sweep.axes]
    m = len(grid_values(sweep.axes, sweep.points)[0])
    refused = np.zeros((m, m) if len(sweep.axes) > 1 else (m,), dtype=bool)
    for index, record in records.items():
        if record.get('status') == PointStatus.REFUSED and len(sweep.axes) == 1 \
                and index < m:
            refused[index] = True
        elif record.get('status') == PointStatus.REFUSED and index < m * m:
            refused[index // m, index % m] = True
    for n, (key, title) in enumerate(MAP_QUANTITIES):
        ax = grid[n // 2][n % 2]
        handles = []
        if len(sweep.axes) == 1:
            xs = np.asarray(grid_values(sweep.axes, sweep.points)[0], dtype=float)
            ys = np.array([np.nan if records.get(i, {}).get(key) is None
                           or records[i].get('status') != PointStatus.OK
                           else _map_value(key, records[i][key]) for i in range(len(xs))])
            ax.plot(xs, ys, 'o-', label=title)
            if refused.any():
                handles.append(ax.plot(xs[refused], np.zeros(int(refused.sum())), 'x',
                                       color=refused_colour, label='refused (no run)')[0])
            ax.set_xlabel(axis_label(names[0]))
            if key == 'stability':
                ax.set_yticks(range(len(STABILITY_LEVELS)), STABILITY_LEVELS)
                ax.set_ylim(-0.5, len(STABILITY_LEVELS) - 0.5)
            else:
                ax.set_ylabel(title)
            if sweep.axes[0].log:
                ax.set_xscale('log')
        else:
            first, second, plane = _plane(sweep, records, key)
            empty = np.isnan(plane) & ~refused
            shown = np.ma.masked_invalid(plane)
            if key == 'stability':
                cmap = ListedColormap(STABILITY_COLOURS)
                norm = BoundaryNorm(np.arange(len(STABILITY_LEVELS) + 1) - 0.5, cmap.N)
                mesh = ax.pcolormesh(first, second, shown, cmap=cmap, norm=norm,
                                     shading='nearest')
                present = {int(v) for v in plane[np.isfinite(plane)]}
                handles += [Patch(facecolor=colour, label=level)
                            for i, (level, colour) in enumerate(zip(STABILITY_LEVELS,
                                                                    STABILITY_COLOURS))
                            if i in present]
            elif np.isfinite(plane).any():
                mesh = ax.pcolormesh(first, second, shown, cmap=matplotlib.colormaps['viridis'],
                                     shading='nearest')
                figure.colorbar(mesh, ax=ax, label=title if '[' in title else f'{title} [count]')
            else:
                ax.text(0.5, 0.5, 'no value at any point', transform=ax.transAxes,
                        ha='center', va='center', bbox={'facecolor': 'white'})
            # Refused points and points without a value, each its own grey.
            greys = np.where(refused, 1.0, np.where(empty, 0.0, np.nan))
            if np.isfinite(greys).any():
                ax.pcolormesh(first, second, np.ma.masked_invalid(greys),
                              cmap=ListedColormap([empty_colour, refused_colour]), vmin=0.0,
                              vmax=1.0, shading='nearest')
            if refused.any():
                handles.append(Patch(facecolor=refused_colour, label='refused (no run)'))
            if empty.any():
                handles.append(Patch(facecolor=empty_colour, label='ran, no value'))
            if boundary is not None and np.nanmin(boundary) < 1.0 < np.nanmax(boundary):
                ax.contour(first, second, boundary, levels=[1.0], colors='k', linewidths=1.5)
            ax.set_xlabel(axis_label(names[0]))
            ax.set_ylabel(axis_label(names[1]))
            if sweep.axes[0].log:
                ax.set_xscale('log')
            if sweep.axes[1].log:
                ax.set_yscale('log')
        if handles:
            # A map is filled everywhere, so matplotlib's 'best' place (which it finds by
            # testing every cell of the mesh: about 2 s for a 50 x 50 sweep) is a corner over
            # the data anyway: the upper right one, where it put it on the README's sweep.
            ax.legend(handles=handles, fontsize='small', framealpha=0.85,
                      loc='best' if len(sweep.axes) == 1 else 'upper right')
        ax.set_title(title)
    note = ''
    if len(sweep.axes) > 2:
        note = '; other axes at their first value'
    line = ''
    if boundary is not None and np.any(np.isfinite(boundary)):
        low, high = np.nanmin(boundary), np.nanmax(boundary)
        line = ('; black line: linear sampled loop, spectral radius 1' if low < 1.0 < high
                else f'; linear sampled loop: spectral radius {low:.6f} to {high:.6f}')
    figure.suptitle(f'{sweep.scenario.name}: {len(records)} points{line}{note}')
    return figure

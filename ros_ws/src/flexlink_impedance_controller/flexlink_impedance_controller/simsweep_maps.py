"""Outputs of a full-scenario sweep: the CSV table, the maps and the linear boundary (no rclpy).

The records are those of :func:`.simsweep.read_results`; :func:`linear_boundary` evaluates the
linear sampled loop over the same grid (:class:`.sweep.SweepEvaluator`) so that the maps show
where the linear analysis puts the stability boundary.
"""

from dataclasses import replace

import numpy as np

from flexlink_msgs_py.params import ParameterError
from flexlink_plant.model import BeamParameters

from .placement import DesignError
from .runparams import resolve_run
from .scenario import ScenarioError
from .settings import CONTROLLER_NODE_SPECS, ControllerSettings
from .simsweep import grid_values, PointStatus, set_text

__all__ = ['CSV_KEYS', 'MAP_QUANTITIES', 'LINEAR_AXES', 'write_points_csv', 'linear_boundary',
           'write_maps']

#: Axes the linear evaluator (sweep.py) follows: controller parameters and the wall's spring.
LINEAR_AXES = frozenset(spec.name for spec in CONTROLLER_NODE_SPECS) | {'wall.stiffness'}
#: Summary values shown in the maps: (key, title).
MAP_QUANTITIES = (('separations', 'separations after the first contact'),
                  ('peak_force_n', 'peak contact force [N]'),
                  ('settling_time_s', 'force settling time (5 %) [s]'),
                  ('stable', 'stable (1) / unstable (0)'))
#: Columns of the CSV table after the index and the axes.
CSV_KEYS = ('status', 'exit_code', 'separations', 'contact_time_s', 'final_force_n',
            'peak_force_n', 'settling_time_s', 'max_abs_command', 'refused_commands', 'stable',
            'reason')


def write_points_csv(sweep, records, path) -> None:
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


def _plane(sweep, records, key):
    """``key`` over the first two axes (the others at their first value), NaN if absent."""
    values = grid_values(sweep.axes, sweep.points)
    m = len(values[0])
    plane = np.full((m, m), np.nan)
    for j in range(m):
        for i in range(m):
            record = records.get(i + m * j)
            if record is None or record.get('status') != PointStatus.OK:
                continue
            value = record.get(key)
            if value is not None:
                plane[j, i] = float(value)
    return np.array(values[0], dtype=float), np.array(values[1], dtype=float), plane


def linear_boundary(sweep, max_evaluators=200) -> np.ndarray:
    """Spectral radius of the linear sampled loop over the first two axes (sweep.py).

    Per grid cell the free-phase gains (with the cell's parameters) are evaluated in free
    motion and the contact gains (the scenario's, over the same values) against the cell's
    wall stiffness, with :class:`.sweep.SweepEvaluator`; the larger radius is returned.

    Returns
    -------
    ndarray, shape (m, m), or None
        None when the grid has fewer than two axes, when one of the first two is not in
        ``LINEAR_AXES`` (the evaluator models the wall as its spring alone), or when it would
        need more than ``max_evaluators`` evaluators.
    """
    from .sweep import SweepEvaluator

    if len(sweep.axes) < 2 or not all(a.name in LINEAR_AXES for a in sweep.axes[:2]):
        return None
    values = grid_values(sweep.axes, sweep.points)
    m = len(values[0])
    impedance = ('impedance.mass', 'impedance.damping', 'impedance.stiffness')
    evaluators, radius_of = {}, {}
    rho = np.full((m, m), np.nan)
    others = {a.name: values[n][0] for n, a in enumerate(sweep.axes[2:], start=2)}
    for j, second in enumerate(values[1]):
        for i, first in enumerate(values[0]):
            parameters = {sweep.axes[0].name: first, sweep.axes[1].name: second, **others}
            sets = [set_text(n, v) for n, v in parameters.items()]
            try:
                # The plant overrides reach the values through ``sets`` here as in a run.
                resolved = resolve_run(sweep.run_scenario, sets, sweep.params_file,
                                       check_design=False, with_text=False)
                effective, plant, free = resolved.scenario, resolved.plant, resolved.controller
                contact = dict(free)
                contact.update(effective.contact_gains)
                if plant['wall.damping'] != 0.0:
                    return None
                k_e = float(plant['wall.stiffness']) if plant['wall.enabled'] else 0.0
                radii = []
                phases = [(free, 0.0)]
                if effective.contact_detection is not None:
                    phases.append((contact, k_e))
                for values_, wall in phases:
                    settings = ControllerSettings.from_values(values_)
                    beam = BeamParameters.from_values(values_)
                    key = repr((beam, values_['plant.modes'], wall,
                                replace(settings, impedance_mass=1.0, impedance_damping=1.0,
                                        impedance_stiffness=1.0)))
                    if key not in evaluators:
                        if len(evaluators) >= max_evaluators:
                            return None
                        evaluators[key] = SweepEvaluator(beam, settings, values_['plant.modes'],
                                                         [wall])
                    target = tuple(values_[n] for n in impedance)
                    if (key, target) not in radius_of:
                        free_rho, walls, _ = evaluators[key].spectral_radii(*target)
                        radius_of[key, target] = walls[0] if wall > 0.0 else free_rho
                    radii.append(radius_of[key, target])
                rho[j, i] = max(radii)
            except (ParameterError, DesignError, ScenarioError, ValueError, TypeError):
                continue
    return rho


def write_maps(sweep, records, path, boundary=None) -> None:
    """PNG maps of ``MAP_QUANTITIES`` over the first two axes (a line plot for one axis).

    Parameters
    ----------
    boundary : ndarray, optional
        Linear spectral radius over the first two axes (:func:`linear_boundary`); its level 1
        is drawn on every panel.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, grid = plt.subplots(2, 2, figsize=(12.0, 9.0), squeeze=False)
    names = [a.name for a in sweep.axes]
    for n, (key, title) in enumerate(MAP_QUANTITIES):
        ax = grid[n // 2][n % 2]
        if len(sweep.axes) == 1:
            xs = grid_values(sweep.axes, sweep.points)[0]
            ys = [np.nan if records.get(i, {}).get(key) is None else float(records[i][key])
                  for i in range(len(xs))]
            ax.plot(xs, ys, 'o-')
            ax.set_xlabel(names[0])
            if sweep.axes[0].log:
                ax.set_xscale('log')
        else:
            first, second, plane = _plane(sweep, records, key)
            cmap = matplotlib.colormaps['RdYlGn' if key == 'stable' else 'viridis']
            cmap = cmap.with_extremes(bad='0.8')
            limits = {'vmin': 0.0, 'vmax': 1.0} if key == 'stable' else {}
            mesh = ax.pcolormesh(first, second, np.ma.masked_invalid(plane), cmap=cmap,
                                 shading='nearest', **limits)
            figure.colorbar(mesh, ax=ax)
            if boundary is not None and np.nanmin(boundary) < 1.0 < np.nanmax(boundary):
                ax.contour(first, second, boundary, levels=[1.0], colors='k', linewidths=1.5)
            ax.set_xlabel(names[0])
            ax.set_ylabel(names[1])
            if sweep.axes[0].log:
                ax.set_xscale('log')
            if sweep.axes[1].log:
                ax.set_yscale('log')
        ax.set_title(title)
    note = ''
    if len(sweep.axes) > 2:
        note = '; other axes at their first value'
    line = ''
    if boundary is not None and np.any(np.isfinite(boundary)):
        low, high = np.nanmin(boundary), np.nanmax(boundary)
        line = ('; black line: linear sampled loop, spectral radius 1' if low < 1.0 < high
                else f'; linear sampled loop: spectral radius {low:.6f} to {high:.6f}')
    figure.suptitle(f'{sweep.scenario.name}: {len(records)} points, grey = refused or no '
                    f'value{line}{note}')
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)

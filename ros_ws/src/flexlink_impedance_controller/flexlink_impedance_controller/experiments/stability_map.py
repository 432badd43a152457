"""Stability map of the sampled closed loop over target impedance and wall stiffness (no rclpy).

For every point of a grid over the target impedance (M fixed, C and K swept) the sliding
surface is designed by :func:`.surface.surface_on` (what :func:`.surface.design_surface` calls),
and the spectral radius of the one-period transition matrix of the linearised sampled loop
(:class:`.closed_loop.HeldLoop`, what :func:`.closed_loop.sampled_closed_loop` uses: zero-order
hold of u at ``control.period``, exact plant, forward-Euler controller states) is taken in
free motion and in contact with each wall stiffness k_e. A point is stable for k_e when that
spectral radius is below 1.

The impedance is given either by its two real poles p1, p2 [rad/s] (``axes='poles'``):
``C = -M (p1 + p2)``, ``K = M p1 p2``, or directly by K [N/m] and C [N s/m] (``axes='kc'``).

What does not change across the grid is computed once: the design model, the transform ``T``
(:func:`.surface.surface_transform`, it depends on ``B`` only), and per wall stiffness the
plant's zero-order-hold discretisation (one :class:`.closed_loop.HeldLoop` each). Per point
only the design model's matrices, the pole placement, the assembly of the transition matrix and
its eigenvalues remain. The points are split into chunks evaluated by a pool of processes.
"""

from dataclasses import dataclass, replace
import math
import multiprocessing
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from flexlink_msgs_py.blas import one_blas_thread
from flexlink_plant.model import BeamParameters, modal_model

from flexlink_impedance_controller.design.closed_loop import HeldLoop
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.experiments.defaults import (
    AXES, DEFAULT_POINTS, DEFAULT_RANGES, DEFAULT_STIFFNESSES, ImpedanceAxes)
from flexlink_impedance_controller.design.surface import (
    design_model_matrices, surface_on, surface_transform, SurfaceDesign)

__all__ = ['SweepResult', 'impedance_of', 'SweepEvaluator', 'run_sweep', 'write_csv',
           'write_png', 'boundary_summary', 'map_figure', 'rate_norm', 'growth_rate']


#: Names of the two axes, for the CSV header and the plot labels.
AXIS_NAMES = {ImpedanceAxes.POLES.value: ('p1', 'p2'), ImpedanceAxes.KC.value: ('K', 'C')}
AXIS_LABELS = {ImpedanceAxes.POLES.value: ('pole p1 [rad/s]', 'pole p2 [rad/s]'),
               ImpedanceAxes.KC.value: ('stiffness K [N/m]', 'damping C [N s/m]')}


def _axes(axes) -> str:
    """The name of a parametrisation (an :class:`ImpedanceAxes` or its value)."""
    try:
        return ImpedanceAxes(axes).value
    except ValueError:
        raise ValueError(f'axes must be one of {AXES}, found {axes!r}') from None


def _grid_axes(axes, points, n_stiffnesses, ranges=None) -> tuple:
    """The two axis vectors of the impedance grid.

    Parameters
    ----------
    axes : ImpedanceAxes or str
        ``'poles'`` or ``'kc'``.
    points : int
        Total grid points; each axis gets ``floor(sqrt(points / n_stiffnesses))`` values.
    n_stiffnesses : int
        Number of wall stiffnesses the impedance grid is evaluated at.
    ranges : ((float, float), (float, float)), optional
        (low, high) of each axis; default ``DEFAULT_RANGES[axes]``.

    Returns
    -------
    (ndarray, ndarray)
        Values of the first and the second axis (linearly spaced).
    """
    axes = _axes(axes)
    if isinstance(points, bool) or not isinstance(points, int) or points < 4:
        raise ValueError(f'points must be an integer >= 4, found {points!r}')
    if isinstance(n_stiffnesses, bool) or not isinstance(n_stiffnesses, int) \
            or n_stiffnesses < 1:
        raise ValueError(f'n_stiffnesses must be an integer >= 1, found {n_stiffnesses!r}')
    side = math.isqrt(points // n_stiffnesses)
    if side < 2:
        raise ValueError(f'points = {points} gives fewer than 2 values per axis for '
                         f'{n_stiffnesses} wall stiffnesses; expected >= {4 * n_stiffnesses}')
    ranges = DEFAULT_RANGES[axes] if ranges is None else ranges
    vectors = []
    for name, (low, high) in zip(AXIS_NAMES[axes], ranges):
        low, high = float(low), float(high)
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f'range of {name} must be finite with low < high, found '
                             f'({low!r}, {high!r})')
        if axes == ImpedanceAxes.POLES and high >= 0.0:
            raise ValueError(f'poles must be < 0 (a stable target impedance), found the range '
                             f'of {name} up to {high!r}')
        if axes == ImpedanceAxes.KC and low <= 0.0 and name == 'K':
            raise ValueError(f'K must be > 0 (K = 0 leaves eta uncontrollable), found the '
                             f'range starting at {low!r}')
        if axes == ImpedanceAxes.KC and low < 0.0:
            raise ValueError(f'C must be >= 0, found the range starting at {low!r}')
        vectors.append(np.linspace(low, high, side))
    return vectors[0], vectors[1]


def impedance_of(axes: 'ImpedanceAxes | str', first: float, second: float, mass: float
                 ) -> tuple[float, float, float]:
    """Target impedance (M, C, K) of a grid point.

    Parameters
    ----------
    axes : ImpedanceAxes or str
        ``'poles'``: ``first, second`` are the poles p1, p2 [rad/s]; ``'kc'``: they are
        K [N/m] and C [N s/m].
    mass : float
        M [kg].

    Returns
    -------
    (float, float, float)
        M [kg], C [N s/m], K [N/m].
    """
    if _axes(axes) == ImpedanceAxes.POLES:
        return mass, -mass * (first + second), mass * first * second
    return mass, second, first


class SweepEvaluator:
    """Sampled spectral radii for many target impedances of one controller and plant.

    Parameters
    ----------
    beam : BeamParameters
    settings : ControllerSettings
        Everything but the target impedance (mass, damping, stiffness are replaced per
        point).
    n_plant : int
        Plant modes of the closed loop (>= ``settings.design_modes``).
    stiffnesses : sequence of float
        Wall stiffnesses k_e [N/m]; free motion (k_e = 0) is always evaluated too.
    """

    def __init__(self, beam: BeamParameters, settings: ControllerSettings, n_plant: int,
                 stiffnesses: Sequence[float]) -> None:
        if not isinstance(settings, ControllerSettings):
            raise TypeError(f'settings must be ControllerSettings, found '
                            f'{type(settings).__name__}')
        self.settings = settings
        self.stiffnesses = tuple(float(k) for k in stiffnesses)
        for k in self.stiffnesses:
            if not (math.isfinite(k) and k >= 0.0):
                raise ValueError(f'wall stiffness must be finite and >= 0, found {k!r}')
        self.design_model = modal_model(beam, settings.design_modes)
        self.plant_model = modal_model(beam, n_plant)
        self._T = surface_transform(design_model_matrices(self.design_model, 1.0)[1])
        # The plant's zero-order-hold discretisation per wall stiffness.
        self._loops = {k_e: HeldLoop(self.plant_model, settings.design_modes, k_e,
                                     settings.control_period)
                       for k_e in {0.0, *self.stiffnesses}}

    def transition_matrix(self, design: SurfaceDesign, k_e: float) -> np.ndarray:
        """One-period transition matrix of the sampled loop (as ``sampled_closed_loop``)."""
        return self._loops[float(k_e)].transition_matrix(design)

    def design_for(self, mass: float, damping: float, stiffness: float) -> SurfaceDesign:
        """The surface for the target impedance (M [kg], C [N s/m], K [N/m])."""
        return surface_on(self.design_model,
                          replace(self.settings,  # type: ignore[type-var]  # a dataclass
                                  impedance_mass=float(mass),
                                  impedance_damping=float(damping),
                                  impedance_stiffness=float(stiffness)), self._T)

    def spectral_radii(self, mass: float, damping: float, stiffness: float
                       ) -> tuple[float, list[float], str]:
        """Sampled spectral radii: free motion, then each wall stiffness.

        Returns
        -------
        (float, list of float, str)
            Free-motion radius, the radii for ``stiffnesses`` (NaN when the design is
            refused) and the refusal reason ('' when designed).
        """
        try:
            design = self.design_for(mass, damping, stiffness)
        except (DesignError, ValueError, np.linalg.LinAlgError) as error:
            return math.nan, [math.nan] * len(self.stiffnesses), str(error)
        radii = {k_e: loop.spectral_radius(design) for k_e, loop in self._loops.items()}
        return radii[0.0], [radii[k] for k in self.stiffnesses], ''


@dataclass
class SweepResult:
    """A stability map.

    Attributes
    ----------
    axes : ImpedanceAxes or str
        ``'poles'`` or ``'kc'``.
    first, second : ndarray, shape (n1,), (n2,)
        Axis values (p1, p2 [rad/s] or K [N/m], C [N s/m]).
    stiffnesses : tuple of float
        Wall stiffnesses [N/m].
    mass : float
        Target mass M [kg].
    radius : ndarray, shape (n_stiffnesses, n2, n1)
        Sampled spectral radius [-] (NaN: design refused).
    free_radius : ndarray, shape (n2, n1)
        Free-motion sampled spectral radius [-].
    refused : dict
        (i2, i1) -> reason for refused designs.
    control_period : float
        T_c [s].
    law : str
        ``controller.law`` mapped (its linear form for a law other than the sliding-mode
        law).
    """

    axes: str
    first: np.ndarray
    second: np.ndarray
    stiffnesses: tuple
    mass: float
    radius: np.ndarray
    free_radius: np.ndarray
    refused: dict
    control_period: float
    law: str = 'sliding_mode'

    @property
    def stable(self) -> np.ndarray:
        """``radius < 1`` (False where refused)."""
        return np.nan_to_num(self.radius, nan=np.inf) < 1.0

    @property
    def n_points(self) -> int:
        """Grid points (impedance points times wall stiffnesses)."""
        return int(self.radius.size)


_WORKER: dict = {}


def _init_worker(beam, settings, n_plant, stiffnesses, values=None):
    one_blas_thread()
    if values is not None:  # a law other than the sliding-mode law: its linear form
        from flexlink_impedance_controller.experiments.law_stability_map import LawSweepEvaluator
        _WORKER['evaluator'] = LawSweepEvaluator(values, n_plant, stiffnesses)
        return
    _WORKER['evaluator'] = SweepEvaluator(beam, settings, n_plant, stiffnesses)


def _evaluate_chunk(chunk):
    evaluator = _WORKER['evaluator']
    return [(index, *evaluator.spectral_radii(*impedance)) for index, impedance in chunk]


def run_sweep(beam: BeamParameters, settings: ControllerSettings, n_plant: int,
              stiffnesses: Sequence[float] = DEFAULT_STIFFNESSES,
              axes: 'ImpedanceAxes | str' = 'poles', points: Any = DEFAULT_POINTS,
              ranges: Any = None, processes: int | None = None, chunk_size: int = 50,
              progress: Callable[..., object] | None = None,
              law_values: dict[str, Any] | None = None) -> 'SweepResult':
    """Compute the stability map.

    Parameters
    ----------
    beam : BeamParameters
    settings : ControllerSettings
        Controller settings; ``mass`` is the fixed M, ``damping`` and ``stiffness`` are
        swept.
    n_plant : int
        Plant modes.
    stiffnesses : sequence of float
        Wall stiffnesses k_e [N/m].
    axes, points, ranges
        See :func:`_grid_axes`.
    processes : int, optional
        Worker processes (default: the number of cores, at most 2 chunks' worth); 1 runs in
        this process.
    chunk_size : int
        Impedance points per task.
    progress : callable, optional
        ``progress(done, total)`` in grid points, after each chunk.
    law_values : dict, optional
        Every controller-node parameter of a ``controller.law`` other than the sliding-mode
        law: its linear form's loop is mapped instead of the sliding surface's
        (:class:`.law_stability_map.LawSweepEvaluator`).

    Returns
    -------
    SweepResult
    """
    stiffnesses = tuple(float(k) for k in stiffnesses)
    if not stiffnesses:
        raise ValueError('stiffnesses must not be empty')
    axes = _axes(axes)
    first, second = _grid_axes(axes, points, len(stiffnesses), ranges)
    mass = settings.impedance_mass
    # Cells sharing one impedance (with poles, (p1, p2) and (p2, p1): the sum and the
    # product are exactly symmetric) are evaluated once.
    cells: dict = {}
    for i2, b in enumerate(second):
        for i1, a in enumerate(first):
            cells.setdefault(impedance_of(axes, float(a), float(b), mass), []).append((i2, i1))
    tasks = list(enumerate(cells))
    impedances = [impedance for _, impedance in tasks]
    chunks = [tasks[i:i + chunk_size] for i in range(0, len(tasks), chunk_size)]
    if processes is None:
        processes = os.cpu_count() or 1
    processes = max(1, min(int(processes), len(chunks)))
    shape = (second.size, first.size)
    radius = np.full((len(stiffnesses),) + shape, np.nan)
    free_radius = np.full(shape, np.nan)
    refused = {}
    total = radius.size
    done = 0
    args = (beam, settings, n_plant, stiffnesses, law_values)

    def store(results):
        nonlocal done
        for index, free, radii, reason in results:
            for cell in cells[impedances[index]]:
                free_radius[cell] = free
                radius[(slice(None),) + cell] = radii
                if reason:
                    refused[cell] = reason
                done += len(stiffnesses)
        if progress is not None:
            progress(done, total)

    if processes == 1:
        _init_worker(*args)
        for chunk in chunks:
            store(_evaluate_chunk(chunk))
    else:
        with multiprocessing.get_context().Pool(processes, initializer=_init_worker,
                                                initargs=args) as pool:
            for results in pool.imap_unordered(_evaluate_chunk, chunks):
                store(results)
    return SweepResult(axes=axes, first=first, second=second, stiffnesses=stiffnesses,
                       mass=mass, radius=radius, free_radius=free_radius, refused=refused,
                       control_period=settings.control_period,
                       law=settings.controller_law)


def write_csv(result: 'SweepResult', path: str | Path) -> None:
    """One row per grid point: axes, M, C, K, k_e, radius, stable, free radius, reason."""
    names = AXIS_NAMES[result.axes]
    lines = [','.join((*names, 'M', 'C', 'K', 'k_e', 'spectral_radius', 'stable',
                       'free_spectral_radius', 'free_stable', 'refused'))]
    for s, k_e in enumerate(result.stiffnesses):
        for i2, b in enumerate(result.second):
            for i1, a in enumerate(result.first):
                M, C, K = impedance_of(result.axes, float(a), float(b), result.mass)
                rho = result.radius[s, i2, i1]
                free = result.free_radius[i2, i1]
                reason = result.refused.get((i2, i1), '').replace('"', "'")
                lines.append(f'{a:.10g},{b:.10g},{M:.10g},{C:.10g},{K:.10g},{k_e:.10g},'
                             f'{rho:.12g},{int(rho < 1.0)},{free:.12g},{int(free < 1.0)},'
                             f'"{reason}"')
    with open(path, 'w') as stream:
        stream.write('\n'.join(lines) + '\n')


#: Marker and colour of each mark of :func:`write_png`, in turn (told apart in the legend).
MARK_STYLES = (('*', 'black'), ('D', 'tab:orange'), ('s', 'tab:green'), ('^', 'tab:purple'),
               ('v', 'tab:brown'), ('P', 'tab:pink'))
#: Percentile of the positive growth rates at the red end of the map's colour scale.
UNSTABLE_PERCENTILE = 50.0
#: Colour of the refused designs (no spectral radius) on the maps.
REFUSED_COLOUR = '0.55'


def growth_rate(result: 'SweepResult') -> np.ndarray:
    """ln(rho) / T_c [1/s] of every point: negative decays, positive grows (NaN: refused)."""
    radius = np.where(result.radius > 0, result.radius, np.nan)
    return np.log(radius) / result.control_period


def rate_norm(rate: np.ndarray) -> Any:
    """Diverging colour norm of growth rates, centred on 0, each side scaled to its own range.

    Parameters
    ----------
    rate : ndarray
        Growth rates ln(rho) / T_c [1/s] (NaN ignored).

    Returns
    -------
    matplotlib.colors.TwoSlopeNorm
        ``vcenter`` 0; ``vmin`` the 2nd percentile of the negative rates (the stable points'
        decay: about -0.05 1/s in much of the paper's map, where a symmetric +/- 20 1/s scale
        drew the whole stable region white), ``vmax`` the median of the positive ones (the
        growth spans 0.01 to 150 1/s: on a linear scale to its top, the slowly growing points
        beside the boundary were as white as neutral ones; those above the median are drawn
        at full red). A side without points gets 1e-3 times the other side's extent.
    """
    from matplotlib.colors import TwoSlopeNorm

    finite = rate[np.isfinite(rate)]
    negative, positive = finite[finite < 0], finite[finite > 0]
    low = float(np.percentile(negative, 2.0)) if negative.size else 0.0
    high = float(np.percentile(positive, UNSTABLE_PERCENTILE)) if positive.size else 0.0
    extent = max(-low, high, 1e-9)
    low = low if low < 0.0 else -1e-3 * extent
    high = high if high > 0.0 else 1e-3 * extent
    return TwoSlopeNorm(vmin=low, vcenter=0.0, vmax=high)


def map_figure(result: 'SweepResult', marks: Sequence[tuple[float, float, str]] = ()) -> Any:
    """The stability map as a matplotlib figure (Agg canvas): see :func:`write_png`."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    count = len(result.stiffnesses)
    columns = min(count, 2)
    rows = math.ceil(count / columns)
    figure = Figure(figsize=(6.5 * columns, 5.2 * rows), layout='constrained')
    FigureCanvasAgg(figure)
    axes_grid = figure.subplots(rows, columns, squeeze=False)
    # Colour: the continuous-time growth rate equivalent to the spectral radius,
    # ln(rho) / T_c [1/s]: blue decays, red grows, each side on its own scale (the stable
    # points decay at a few hundredths of 1/s, the unstable ones grow at up to hundreds).
    rate = growth_rate(result)
    labels = AXIS_LABELS[result.axes]
    for s, k_e in enumerate(result.stiffnesses):
        ax = axes_grid[s // columns][s % columns]
        norm = rate_norm(rate[s])
        cmap = matplotlib.colormaps['RdBu_r'].with_extremes(bad=REFUSED_COLOUR)
        mesh = ax.pcolormesh(result.first, result.second, np.ma.masked_invalid(rate[s]),
                             cmap=cmap, norm=norm, shading='nearest')
        handles: list[Any] = []
        if np.nanmin(result.radius[s]) < 1.0 < np.nanmax(result.radius[s]):
            ax.contour(result.first, result.second, result.radius[s], levels=[1.0],
                       colors='k', linewidths=1.5)
            handles.append(Line2D([], [], color='k', linewidth=1.5,
                                  label='boundary: spectral radius 1'))
        if np.isnan(rate[s]).any():
            handles.append(Patch(facecolor=REFUSED_COLOUR, label='design refused'))
        for index, (a, b, label) in enumerate(marks):
            marker, colour = MARK_STYLES[index % len(MARK_STYLES)]
            handles.append(ax.plot([a], [b], linestyle='none', marker=marker, color=colour,
                                   markeredgecolor='white', markersize=11, label=label)[0])
        stable = result.stable[s]
        title = 'free motion' if k_e == 0.0 else f'contact k_e = {k_e:g} N/m'
        ax.set_title(f'{title}: {100.0 * stable.mean():.0f} % stable (rho < 1)')
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        if handles:
            ax.legend(handles=handles, fontsize='small', loc='best', framealpha=0.85)
        bar = figure.colorbar(mesh, ax=ax, extend='both')
        bar.set_label('growth rate ln(rho) / T_c [1/s]: < 0 decays (blue), > 0 grows (red)')
        bar.set_ticks([norm.vmin, norm.vmin / 2.0, 0.0, norm.vmax / 2.0, norm.vmax])
        bar.ax.yaxis.set_major_formatter('{x:.3g}')
    for s in range(count, rows * columns):
        axes_grid[s // columns][s % columns].set_visible(False)
    law = '' if result.law == 'sliding_mode' else \
        f' of controller.law = {result.law} (its linear form)'
    figure.suptitle(f'Sampled closed loop{law} at T_c = {result.control_period:g} s, '
                    f'M = {result.mass:g} kg (colour scales: each side its own range)')
    return figure


def write_png(result: 'SweepResult', path: str | Path,
              marks: Sequence[tuple[float, float, str]] = ()) -> None:
    """Map of the growth rate, one panel per wall stiffness, boundary rho = 1, to ``path``.

    Parameters
    ----------
    result : SweepResult
    path : path-like
        The PNG written.
    marks : sequence of (float, float, str)
        Points (first axis, second axis, label) to mark, e.g. the paper's gains: each its
        own marker and colour, named in the legend.

    Notes
    -----
    The colour is the growth rate ln(rho) / T_c [1/s] on a diverging scale centred on 0,
    each side scaled to its own range (:func:`rate_norm`); refused designs are grey.
    """
    map_figure(result, marks).savefig(path, dpi=110)


def boundary_summary(result: 'SweepResult') -> list[str]:
    """Readable lines on where the stability boundary lies, per wall stiffness."""
    lines = []
    names = AXIS_NAMES[result.axes]
    for s, k_e in enumerate(result.stiffnesses):
        stable = result.stable[s]
        label = 'free motion' if k_e == 0.0 else f'k_e = {k_e:g} N/m'
        text = f'{label}: {int(stable.sum())} of {stable.size} points stable'
        if result.axes == ImpedanceAxes.POLES and stable.any() and not stable.all():
            p1, p2 = np.meshgrid(result.first, result.second)
            slow, fast = np.maximum(p1, p2), np.minimum(p1, p2)
            text += (f'; stable only with the slower pole right of {slow[stable].min():.3g} '
                     f'rad/s (both poles left of it: unstable), stable slower poles span '
                     f'[{slow[stable].min():.3g}, {slow[stable].max():.3g}], fastest stable '
                     f'pole {fast[stable].min():.3g} rad/s')
        elif stable.any() and not stable.all():
            a_grid, b_grid = np.meshgrid(result.first, result.second)
            text += (f'; stable points span {names[0]} in [{a_grid[stable].min():.3g}, '
                     f'{a_grid[stable].max():.3g}] and {names[1]} in '
                     f'[{b_grid[stable].min():.3g}, {b_grid[stable].max():.3g}]')
        lines.append(text)
    return lines

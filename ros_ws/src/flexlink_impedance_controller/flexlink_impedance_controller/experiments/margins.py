"""The robust margin of a choice of vibration poles: the problem and its evaluator (no rclpy).

A :class:`TuneProblem` lists what a tuning run checks: the gain sets of the scenarios (free and
contact impedance targets), the walls (``validation.contact_stiffness`` plus
:data:`.defaults.EXTRA_WALLS`) and the corners of the plant uncertainty
(:func:`plant_corners`). The design is always made on the nominal beam; only the plant the
loop is closed with changes.
:class:`MarginEvaluator` gives, for candidate ``vibration.poles``, the worst-case decay margin

    sigma = -ln(rho) / T_c,   rho = max spectral radius over every checked loop,

and the realised free-motion impedance error (:func:`.closed_loop.impedance_error_peak`). The
search over the poles is in :mod:`.tune`.
"""

from dataclasses import dataclass, field
import itertools
import math
from typing import Sequence

import numpy as np

from flexlink_plant.model import BeamParameters, ModalModel
from flexlink_msgs_py.params import ParameterError
from flexlink_plant.params import BEAM_SPECS, PLANT_SPECS

from flexlink_impedance_controller.design.closed_loop import HeldLoop, impedance_error_peak
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.design.surface import design_surface, surface_on
from flexlink_impedance_controller.experiments.defaults import (
    DEFAULT_MAX_IMPEDANCE_ERROR, DEFAULT_VARY, EXTRA_WALLS)

__all__ = ['TuneProblem', 'problem_for_scenarios', 'plant_corners', 'paper_poles', 'Evaluation',
           'MarginEvaluator']


@dataclass(frozen=True)
class TuneProblem:
    """What a tuning run optimises.

    Attributes
    ----------
    gain_sets : tuple of (str, dict)
        Label and complete controller-node parameter values (controller, ``beam.*``,
        ``plant.modes``) of every phase to design for (free and contact of each scenario);
        ``vibration.poles`` in them is replaced by the candidate.
    walls : tuple of float
        Wall stiffnesses k_e checked besides free motion [N/m].
    corners : tuple of (str, dict)
        Plant variants: label and the ``beam.*`` values changed (the nominal plant first).
    max_impedance_error : float
        Bound on the largest relative impedance error over (0, omega_0] [-].
    name : str
        Scenario names.
    """

    gain_sets: tuple
    walls: tuple
    corners: tuple
    max_impedance_error: float = DEFAULT_MAX_IMPEDANCE_ERROR
    name: str = ''

    @property
    def base_values(self) -> dict:
        """The first gain set (the free phase of the first scenario)."""
        return self.gain_sets[0][1]

    @property
    def n_design(self) -> int:
        """Design modes (vibration pole pairs)."""
        return int(self.base_values['design.modes'])

    @property
    def period(self) -> float:
        """Control period T_c [s]."""
        return float(self.base_values['control.period'])


def plant_corners(values: dict, vary: Sequence = DEFAULT_VARY) -> tuple:
    """The nominal plant and every corner of a box of relative plant variations.

    Parameters
    ----------
    values : dict
        Nominal plant parameters (at least the varied ``beam.*`` names).
    vary : sequence of (str, float)
        Parameter name and relative variation (0 < fraction < 1).

    Returns
    -------
    tuple of (str, dict)
        ``('nominal', {})`` first, then one entry per sign combination, for example
        ``('beam.tip_mass +10%, beam.youngs_modulus -10%', {...: ...})``.
    """
    vary = tuple((str(name), float(fraction)) for name, fraction in vary)
    beam_names = {spec.name for spec in BEAM_SPECS}
    for name, fraction in vary:
        if name not in beam_names:
            raise ValueError(f'--vary {name}: expected one of {", ".join(sorted(beam_names))}, '
                             f'found {name!r}')
        if not (math.isfinite(fraction) and 0.0 < fraction < 1.0):
            raise ValueError(f'--vary {name}={fraction!r}: expected a fraction in (0, 1)')
    corners: list = [('nominal', {})]
    # (no variation: the nominal plant alone, not twice)
    for signs in itertools.product((1, -1), repeat=len(vary)) if vary else ():
        label = ', '.join(f'{name} {"+" if sign > 0 else "-"}{fraction:.0%}'
                          for (name, fraction), sign in zip(vary, signs))
        changes = {name: values[name] * (1.0 + sign * fraction)
                   for (name, fraction), sign in zip(vary, signs)}
        corners.append((label, changes))
    return tuple(corners)


def problem_for_scenarios(scenarios: Sequence, vary: Sequence = DEFAULT_VARY,
                          extra_walls: Sequence = EXTRA_WALLS,
                          max_impedance_error: float = DEFAULT_MAX_IMPEDANCE_ERROR,
                          sets: Sequence = ()) -> 'TuneProblem':
    """The tuning problem of scenarios: their gain sets, walls and plant corners together.

    Parameters
    ----------
    scenarios : sequence of Scenario
        At least one; all must simulate the same beam and use the same ``design.modes`` and
        ``control.period``.
    vary : sequence of (str, float)
        See :func:`plant_corners`.
    extra_walls : sequence of float
        Walls [N/m] checked besides each free phase's ``validation.contact_stiffness``.
    max_impedance_error : float
        > 0.
    sets : sequence of str
        ``name=value`` overrides as for a batch run.

    Returns
    -------
    TuneProblem
        Identical gain sets appear once.
    """
    from flexlink_impedance_controller.runs.parameters import resolve_run
    from flexlink_impedance_controller.scenario.schema import Scenario

    scenarios = list(scenarios)
    if not scenarios or not all(isinstance(sc, Scenario) for sc in scenarios):
        raise TypeError('scenarios must be a non-empty sequence of Scenario, found '
                        + ', '.join(type(sc).__name__ for sc in scenarios))
    if isinstance(max_impedance_error, bool) or not (
            isinstance(max_impedance_error, (int, float)) and max_impedance_error > 0):
        raise ValueError(f'max_impedance_error must be a number > 0, found '
                         f'{max_impedance_error!r}')
    gain_sets: list = []
    walls, plant_reference = {float(k) for k in extra_walls}, None
    shared = ('design.modes', 'control.period', 'plant.modes')
    for scenario in scenarios:
        resolved = resolve_run(scenario, sets, check_design=False, with_text=False)
        plant_values, free = resolved.plant, dict(resolved.controller)
        beam = {n: v for n, v in free.items() if n.startswith('beam.')}
        if plant_reference is None:
            plant_reference = plant_values
        first = gain_sets[0][1] if gain_sets else free
        for name in tuple(beam) + shared:
            if free[name] != first[name]:
                raise ValueError(f'{scenario.source}: {name} = {free[name]!r} differs from '
                                 f'{first[name]!r} of the first scenario; tune them apart')
        contact = dict(free)
        contact.update(resolved.scenario.contact_gains)
        for label, values in ((f'{scenario.name} free', free),
                              (f'{scenario.name} contact', contact)):
            if all(values != other for _, other in gain_sets):
                gain_sets.append((label, values))
        walls |= {float(k) for k in free['validation.contact_stiffness']}
    if gain_sets[0][1]['design.modes'] < 1:
        raise ParameterError('design.modes = 0 refused: tune chooses the vibration poles of '
                             'the design modes, and a rigid design (0 modes) has none')
    high = next(s.high for s in PLANT_SPECS if s.name == 'wall.stiffness')
    for k in walls:
        if not (math.isfinite(k) and 0.0 < k <= high):  # type: ignore[operator]  # bounded
            raise ValueError(f'wall stiffness {k!r} refused: must be in (0, {high:g}] N/m (the '
                             'rule of wall.stiffness)')
    assert plant_reference is not None  # set by the first of the scenarios (at least one)
    return TuneProblem(gain_sets=tuple(gain_sets), walls=tuple(sorted(walls)),
                       corners=plant_corners(plant_reference, vary),
                       max_impedance_error=float(max_impedance_error),
                       name=', '.join(sc.name for sc in scenarios))


def paper_poles(problem: TuneProblem) -> list:
    """The paper's rule -alpha_v zeta_i omega_i +/- j omega_i as a flat (re, im) list."""
    values = problem.base_values
    model = ModalModel(BeamParameters.from_values(values), problem.n_design)
    alpha = values['vibration.alpha']
    poles = []
    for omega, zeta in zip(model.omega, model.zeta):
        poles += [-alpha * zeta * omega, omega]
    return [float(p) for p in poles]


@dataclass(frozen=True)
class Evaluation:
    """One candidate's margin and impedance error.

    Attributes
    ----------
    poles : tuple of float
        Flat (re, im) list [rad/s].
    margin_per_s : float
        -ln(rho_max)/T_c [1/s]; -inf when a design is refused.
    spectral_radius : float
        rho_max [-].
    impedance_error_max : float
        Largest relative error over (0, omega_0] of both targets, nominal plant [-].
    impedance_error_frequency : float
        Where [rad/s].
    impedance_error_median : float
        The larger of the two targets' medians over the log grid [-].
    checked : tuple of dict
        One per loop and corner: ``gains`` (label of the gain set), ``corner``,
        ``contact_stiffness`` [N/m], ``spectral_radius``.
    refused : str
        Why a design was refused ('' when designed).
    """

    poles: tuple
    margin_per_s: float
    spectral_radius: float
    impedance_error_max: float
    impedance_error_frequency: float
    impedance_error_median: float
    checked: tuple = field(repr=False, default=())
    refused: str = ''

    @property
    def feasible(self) -> bool:
        """Designed, and every checked loop stable."""
        return not self.refused and self.spectral_radius < 1.0


class MarginEvaluator:
    """Spectral radii of every checked loop of a :class:`TuneProblem` for candidate poles.

    The plants' zero-order-hold matrices (one per corner and wall) are computed once; a
    candidate then costs two surface designs and one eigenvalue problem per loop.

    Parameters
    ----------
    problem : TuneProblem
    """

    def __init__(self, problem: TuneProblem):
        if not isinstance(problem, TuneProblem):
            raise TypeError(f'problem must be a TuneProblem, found {type(problem).__name__}')
        self.problem = problem
        self.beam = BeamParameters.from_values(problem.base_values)
        n_plant = int(problem.base_values['plant.modes'])
        self.nominal_plant = ModalModel(self.beam, n_plant)
        reference = design_surface(self.beam, ControllerSettings.from_values(problem.base_values))
        self._design_model = reference.model
        self._T = reference.T
        self._loops = []
        for label, changes in problem.corners:
            values = dict(problem.base_values)
            values.update(changes)
            model = ModalModel(BeamParameters.from_values(values), n_plant) if changes \
                else self.nominal_plant
            for k_e in (0.0,) + tuple(problem.walls):
                self._loops.append((label, k_e, HeldLoop(model, reference.n_design, k_e,
                                                         problem.period)))

    def _design(self, values):
        """The surface of :func:`.surface.design_surface` for ``values``, reusing the design
        model and the transform T (both depend on the beam and design.modes only)."""
        return surface_on(self._design_model, ControllerSettings.from_values(values), self._T)

    def designs(self, poles: Sequence) -> tuple:
        """Surfaces of every gain set for ``poles`` (flat re, im list) [rad/s]."""
        result = []
        for _, values in self.problem.gain_sets:
            values = dict(values)
            values['vibration.poles'] = [float(p) for p in poles]
            result.append(self._design(values))
        return tuple(result)

    def radii(self, designs: Sequence) -> list:
        """Checked loops of ``designs`` (one per gain set) with their spectral radii."""
        checked = []
        for (gains, _), design in zip(self.problem.gain_sets, designs):
            for label, k_e, loop in self._loops:
                rho = loop.spectral_radius(design)
                checked.append({'gains': gains, 'corner': label, 'contact_stiffness': k_e,
                                'spectral_radius': rho})
        return checked

    def evaluate(self, poles: Sequence, with_impedance: bool = True,
                 polish: bool = True) -> 'Evaluation':
        """Margin, spectral radii and impedance error of one candidate.

        Parameters
        ----------
        poles : sequence of float
            Flat (re, im) list, 2 n_design numbers [rad/s].
        with_impedance : bool
            Also locate the impedance error peaks (nominal plant).
        polish : bool
            Polish the peaks (:func:`.closed_loop.impedance_error_peak`); the search does not.

        Returns
        -------
        Evaluation
        """
        poles = tuple(float(p) for p in poles)
        if len(poles) != 2 * self.problem.n_design:
            raise ValueError(f'poles: expected {2 * self.problem.n_design} numbers (re, im per '
                             f'design mode), found {len(poles)}')
        try:
            designs = self.designs(poles)
        except (DesignError, ValueError, np.linalg.LinAlgError) as error:
            return Evaluation(poles, -math.inf, math.inf, math.inf, math.nan, math.inf,
                              refused=str(error))
        checked = self.radii(designs)
        rho = max(entry['spectral_radius'] for entry in checked)
        margin = -math.log(rho) / self.problem.period if rho > 0 else math.inf
        error_max, error_at, error_median = math.nan, math.nan, math.nan
        if with_impedance:
            peaks = [impedance_error_peak(d, self.nominal_plant, polish=polish)
                     for d in designs]
            worst = max(peaks, key=lambda p: p.maximum)
            error_max, error_at = worst.maximum, worst.frequency
            error_median = max(p.median for p in peaks)
        return Evaluation(poles, margin, rho, error_max, error_at, error_median,
                          tuple(checked))

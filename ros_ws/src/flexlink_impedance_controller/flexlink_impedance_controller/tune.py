"""Choosing the vibration poles of a design for a scenario, robustly (no rclpy).

The paper places each design mode's sliding pole at ``-alpha_v zeta_i omega_i +/- j omega_i``;
with zeta_1 = 2.4e-4 the first mode keeps 1.2 % damping and rings for tens of seconds. This
module searches the explicit ``vibration.poles`` (flat ``re_1, im_1, ..., re_n, im_n``, the
same list for the free-phase and the contact-phase gains of a scenario) for the largest
worst-case decay margin of the sampled closed loop

    sigma = -ln(rho) / T_c,   rho = max spectral radius over every checked loop,

where the checked loops are: both gain sets (free and contact impedance targets) times free
motion and every wall of ``validation.contact_stiffness`` plus 10,000 N/m, times the nominal
plant and every corner of the plant uncertainty (tip mass and EI +/- 10 % by default). The
design is always made on the nominal beam; only the plant the loop is closed with changes.
The search is constrained by a bound on the realised free-motion impedance error over
(0, omega_0] (:func:`.design.impedance_error_peak`, nominal plant, both targets).

The search is a deterministic multi-start Nelder-Mead (start points from ``seed``) in
log-coordinates of the poles, run in parallel processes; its evaluated points give a
trade-off front (impedance error against margin) whose members are confirmed by ROS-free
batch runs of the scenario (:func:`confirm_candidate`), also with the plant alone
perturbed (:func:`run_plant_perturbed`).
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
import itertools
import math
import os
from typing import Callable, Iterable, Optional, Sequence

import numpy as np
from scipy.linalg import expm
import yaml

from flexlink_plant.model import BeamParameters, ModalModel
from flexlink_plant.params import BEAM_SPECS
from flexlink_plant.plant import PlantDiverged

from .metrics import summarize
from .closed_loop import HeldLoop, impedance_error_peak
from .placement import DesignError
from .surface import design_surface, surface_on
from .settings import ControllerSettings

__all__ = ['DEFAULT_VARY', 'EXTRA_WALLS', 'DEFAULT_MAX_IMPEDANCE_ERROR', 'TuneProblem',
           'problem_for_scenarios', 'plant_corners', 'MarginEvaluator', 'Evaluation',
           'TuneResult', 'tune', 'pareto_front', 'default_bounds', 'paper_poles',
           'start_points', 'softest_corner', 'confirm_candidate', 'confirm_all',
           'run_plant_perturbed', 'poles_set_option', 'ideal_target_contact',
           'params_document', 'write_params_file', 'evaluation_to_dict']

#: Plant parameters varied by default and by how much (relative, +/-).
DEFAULT_VARY = (('beam.tip_mass', 0.1), ('beam.youngs_modulus', 0.1))
#: Walls checked besides ``validation.contact_stiffness`` [N/m].
EXTRA_WALLS = (10000.0,)
#: Default bound on the largest relative impedance error over (0, omega_0] [-].
DEFAULT_MAX_IMPEDANCE_ERROR = 1.3
#: Bounds of |Re p| and |Im p| of the searched vibration poles [rad/s].
POLE_REAL_RANGE = (0.05, 300.0)
POLE_IMAG_RANGE = (0.01, 300.0)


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
    def base_values(self):
        """The first gain set (the free phase of the first scenario)."""
        return self.gain_sets[0][1]

    @property
    def n_design(self):
        """Design modes (vibration pole pairs)."""
        return int(self.base_values['design.modes'])

    @property
    def period(self):
        """Control period T_c [s]."""
        return float(self.base_values['control.period'])

    def with_bound(self, bound: float) -> 'TuneProblem':
        """The same problem with another impedance-error bound."""
        return TuneProblem(self.gain_sets, self.walls, self.corners, float(bound), self.name)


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
    corners = [('nominal', {})]
    for signs in itertools.product((1, -1), repeat=len(vary)):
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
    from .runparams import resolve_run
    from .scenario import Scenario

    scenarios = list(scenarios)
    if not scenarios or not all(isinstance(sc, Scenario) for sc in scenarios):
        raise TypeError('scenarios must be a non-empty sequence of Scenario, found '
                        + ', '.join(type(sc).__name__ for sc in scenarios))
    if isinstance(max_impedance_error, bool) or not (
            isinstance(max_impedance_error, (int, float)) and max_impedance_error > 0):
        raise ValueError(f'max_impedance_error must be a number > 0, found '
                         f'{max_impedance_error!r}')
    gain_sets, walls, plant_reference = [], {float(k) for k in extra_walls}, None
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
    for k in walls:
        if not (math.isfinite(k) and k > 0.0):
            raise ValueError(f'wall stiffness must be finite and > 0, found {k!r}')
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
    def feasible(self):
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
            Polish the peaks (:func:`.design.impedance_error_peak`); the search does not.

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


# --------------------------------------------------------------------------------------------
# Search


def _to_x(poles):
    poles = np.asarray(poles, float).reshape(-1, 2)
    re = np.clip(np.abs(poles[:, 0]), *POLE_REAL_RANGE)
    im = np.clip(np.abs(poles[:, 1]), *POLE_IMAG_RANGE)
    return np.column_stack([np.log(re), np.log(im)]).reshape(-1)


def _to_poles(x):
    x = np.asarray(x, float).reshape(-1, 2)
    re = np.exp(np.clip(x[:, 0], *np.log(POLE_REAL_RANGE)))
    im = np.exp(np.clip(x[:, 1], *np.log(POLE_IMAG_RANGE)))
    return [float(v) for pair in zip(-re, im) for v in pair]


def _score(evaluation, bound):
    """Quantity minimised by the search: -margin, penalised beyond the error bound."""
    if evaluation.refused or not math.isfinite(evaluation.margin_per_s):
        return 1e6
    excess = max(0.0, math.log(evaluation.impedance_error_max / bound))
    return -evaluation.margin_per_s + 10.0 * excess


_WORKER = {}


def _init_worker(problem):
    _WORKER['evaluator'] = MarginEvaluator(problem)


def _local_search(job):
    """Nelder-Mead from one start; returns every evaluation (in order)."""
    from scipy.optimize import minimize

    start, budget, bound = job
    evaluator = _WORKER['evaluator']
    history = []

    def score(x):
        evaluation = evaluator.evaluate(_to_poles(x), polish=False)
        history.append(evaluation)
        return _score(evaluation, bound)

    x0 = _to_x(start)
    simplex = [x0] + [x0 + 0.5 * np.eye(x0.size)[i] for i in range(x0.size)]
    minimize(score, x0, method='Nelder-Mead',
             options={'maxfev': int(budget), 'initial_simplex': np.array(simplex),
                      'xatol': 1e-4, 'fatol': 1e-5})
    return history


def start_points(problem: TuneProblem, n_starts: int, seed: int) -> list:
    """Deterministic start points: the paper's rule first, then log-uniform random pairs.

    Returns
    -------
    list of list of float
        Flat (re, im) lists [rad/s].
    """
    rng = np.random.default_rng(seed)
    starts = [paper_poles(problem)]
    model = ModalModel(BeamParameters.from_values(problem.base_values), problem.n_design)
    while len(starts) < n_starts:
        poles = []
        for omega in model.omega:
            poles += [-float(np.exp(rng.uniform(np.log(0.2), np.log(30.0)))),
                      float(omega * np.exp(rng.uniform(np.log(0.05), np.log(1.5))))]
        starts.append(poles)
    return starts[:n_starts]


@dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune`.

    Attributes
    ----------
    problem : TuneProblem
    best : Evaluation
        Largest margin within ``problem.max_impedance_error``.
    front : tuple of Evaluation
        Non-dominated feasible evaluations (impedance error against margin) over the
        searches for every bound, at most 6 spread in error plus ``best``, error ascending.
    paper : Evaluation
        The paper's rule, for comparison.
    evaluations : int
        Candidates evaluated.
    bounds : tuple of float
        Impedance-error bounds searched (the trade-off front's support).
    """

    problem: TuneProblem
    best: Evaluation
    front: tuple
    paper: Evaluation
    evaluations: int
    bounds: tuple = ()


def pareto_front(evaluations: Iterable, bound: float = math.inf, size: int = 6) -> tuple:
    """Non-dominated feasible evaluations (smaller impedance error, larger margin).

    Parameters
    ----------
    evaluations : iterable of Evaluation
    bound : float
        Only evaluations with impedance error <= bound.
    size : int
        At most this many, spread over the front by impedance error (both ends kept).

    Returns
    -------
    tuple of Evaluation
        Impedance error ascending.
    """
    pool = sorted((e for e in evaluations if e.feasible and e.impedance_error_max <= bound),
                  key=lambda e: (e.impedance_error_max, -e.margin_per_s))
    front = []
    for evaluation in pool:
        if not front or evaluation.margin_per_s > front[-1].margin_per_s:
            front.append(evaluation)
    if len(front) > size:
        # spread evenly in log(impedance error), both ends kept
        logs = np.log([e.impedance_error_max for e in front])
        targets = np.linspace(logs[0], logs[-1], size)
        picks = sorted({int(np.argmin(np.abs(logs - t))) for t in targets})
        front = [front[i] for i in picks]
    return tuple(front)


def default_bounds(bound: float) -> tuple:
    """Impedance-error bounds searched for the trade-off front around ``bound``."""
    return tuple(sorted({round(bound * f, 6) for f in (0.85, 1.0, 1.25, 2.0)}))


def tune(problem: TuneProblem, n_starts: int = 4, budget: int = 250, seed: int = 0,
         workers: Optional[int] = None, bounds: Optional[Sequence] = None,
         progress: Optional[Callable] = None) -> TuneResult:
    """Multi-start search for the vibration poles of largest worst-case margin.

    For each impedance-error bound (``bounds``, which always contains
    ``problem.max_impedance_error``) and each start point, a Nelder-Mead search maximises
    the margin, penalised beyond the bound. All evaluated candidates form the trade-off front.

    Parameters
    ----------
    problem : TuneProblem
    n_starts : int
        Start points per bound (>= 1), the paper's rule among them.
    budget : int
        Evaluations per search (>= 10).
    seed : int
        Seed of the start points; equal seeds give equal results (any ``workers``).
    workers : int, optional
        Processes (default ``os.cpu_count()``); 1 runs in this process.
    bounds : sequence of float, optional
        Bounds for the front (default :func:`default_bounds`).
    progress : callable, optional
        ``progress(done, total, best_margin)`` after each search.

    Returns
    -------
    TuneResult
    """
    if not isinstance(problem, TuneProblem):
        raise TypeError(f'problem must be a TuneProblem, found {type(problem).__name__}')
    for name, value, low in (('n_starts', n_starts, 1), ('budget', budget, 10),
                             ('seed', seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f'{name} must be an integer >= {low}, found {value!r}')
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f'workers must be an integer >= 1, found {workers!r}')
    main = problem.max_impedance_error
    bounds = default_bounds(main) if bounds is None else tuple(float(b) for b in bounds)
    if not all(math.isfinite(b) and b > 0 for b in bounds):
        raise ValueError(f'bounds must be finite numbers > 0, found {bounds!r}')
    bounds = tuple(sorted(set(bounds) | {main}))
    starts = start_points(problem, n_starts, seed)
    jobs = [(start, budget, bound) for bound in bounds for start in starts]
    histories = []
    best_margin = -math.inf

    def collect(history):
        nonlocal best_margin
        histories.append(history)
        ok = [e.margin_per_s for e in history if e.feasible and e.impedance_error_max <= main]
        best_margin = max([best_margin] + ok)
        if progress is not None:
            progress(len(histories), len(jobs), best_margin)

    if workers == 1 or len(jobs) == 1:
        _init_worker(problem)
        for job in jobs:
            collect(_local_search(job))
    else:
        with ProcessPoolExecutor(min(workers, len(jobs)), initializer=_init_worker,
                                 initargs=(problem,)) as pool:
            for history in pool.map(_local_search, jobs):
                collect(history)
    everything = [e for history in histories for e in history]
    within = [e for e in everything if e.feasible and e.impedance_error_max <= main]
    evaluator = _WORKER.get('evaluator')
    if evaluator is None or evaluator.problem is not problem:
        evaluator = MarginEvaluator(problem)
    paper = evaluator.evaluate(paper_poles(problem))
    if within:
        best = max(within, key=lambda e: (e.margin_per_s, -e.impedance_error_max))
    else:
        best = min(everything, key=lambda e: _score(e, main))
    # the search used unpolished peaks: report the polished ones
    best = evaluator.evaluate(best.poles)
    front = [evaluator.evaluate(e.poles) for e in pareto_front(everything)
             if e.poles != best.poles]
    if best.feasible:  # the chosen design is on the front by construction: keep it there
        front.append(best)
    front = tuple(sorted(front, key=lambda e: e.impedance_error_max))
    return TuneResult(problem=problem, best=best, front=front, paper=paper,
                      evaluations=len(everything), bounds=bounds)


# --------------------------------------------------------------------------------------------
# Confirmation by time simulation


def run_plant_perturbed(scenario, plant_changes: dict, sets: Sequence = (),
                        duration: Optional[float] = None) -> tuple:
    """Batch run of ``scenario`` with some plant parameters changed in the plant only.

    The controller keeps the nominal values (scenario and ``sets``) while the simulated plant
    uses ``plant_changes``: ``flexlink batch --plant-set`` (:func:`.batch.run_batch` with
    ``plant_sets``).

    Parameters
    ----------
    scenario : Scenario
    plant_changes : dict
        ``beam.*`` or ``plant.modes`` name -> value of the simulated plant.
    sets : sequence of str
        ``name=value`` overrides for both (as for ``run_batch``).
    duration : float, optional
        Simulated duration [s].

    Returns
    -------
    (RunData, int, str)
        The time series, exit code (0 the scenario's end reached, 1 a switch refused or the
        plant stopped) and the reason.
    """
    from .batch import run_batch

    if not isinstance(plant_changes, dict):
        raise TypeError(f'plant_changes must be a dict, found {type(plant_changes).__name__}')
    plant_sets = [f'{name}={value!r}' for name, value in plant_changes.items()]
    result = run_batch(scenario, sets, duration, plant_sets=plant_sets)
    return result.run, result.exit_code, result.reason


def poles_set_option(poles: Sequence) -> str:
    """The ``--set`` text that gives both gain sets of a run these vibration poles."""
    return 'vibration.poles=[' + ', '.join(f'{p:.12g}' for p in poles) + ']'


def _scenario_with_poles(scenario, poles):
    """The scenario with ``vibration.poles`` in its free and contact gains."""
    from .scenario import scenario_from_dict

    document = dict(scenario.document)
    for phase in ('free', 'contact'):
        if phase not in document:
            continue
        section = dict(document[phase])
        gains = dict(section.get('gains') or {})
        gains['vibration.poles'] = [float(p) for p in poles]
        section['gains'] = gains
        document[phase] = section
    return scenario_from_dict(document, source=scenario.source,
                              raw_text=yaml.safe_dump(document, sort_keys=False))


def _run_numbers(run, exit_code, reason):
    summary = summarize(run)
    decay = summary['vibration_decay'] or {}
    return {'exit_code': exit_code, 'reason': reason, 'separations': summary['separations'],
            'q1_decay_rate_per_s': decay.get('rate_per_s'),
            'peak_force_n': float(np.max(run.force)) if np.all(np.isfinite(run.force))
            else None,
            'max_abs_command': summary['max_abs_command'],
            'final_force_n': summary['final_force_n'],
            'predicted_force_n': summary['predicted_force_n'],
            'force_relative_error': summary['force_relative_error'],
            'settled': summary['settled'], 'stable': summary['stable']}


def confirm_candidate(scenario, poles: Optional[Sequence], duration: Optional[float] = None,
                      plant_only: Optional[dict] = None) -> dict:
    """Batch runs of ``scenario`` with ``poles`` in both gain sets.

    Parameters
    ----------
    scenario : Scenario
    poles : sequence of float
        Flat (re, im) list [rad/s], or None for the scenario's own gains.
    duration : float, optional
        Simulated duration [s] (the scenario's when None).
    plant_only : dict, optional
        Plant parameter changes for a second run with the plant alone perturbed
        (:func:`run_plant_perturbed`); None skips it.

    Returns
    -------
    dict
        ``nominal`` (and ``plant_only``): exit code, separations after the first contact,
        q_1 decay rate [1/s], peak force [N], max |u| [rad/s^2], final and predicted force
        [N] (eqs. 69-71) and their relative error.
    """
    from .batch import run_batch

    runs = {}
    if poles is not None:
        scenario = _scenario_with_poles(scenario, poles)
    try:
        result = run_batch(scenario, duration=duration)
        runs['nominal'] = _run_numbers(result.run, result.exit_code, result.reason)
    except (DesignError, PlantDiverged) as error:
        runs['nominal'] = {'exit_code': 1, 'reason': str(error)}
    if plant_only:
        try:
            runs['plant_only'] = _run_numbers(*run_plant_perturbed(scenario, plant_only,
                                                                   duration=duration))
        except (DesignError, PlantDiverged) as error:
            runs['plant_only'] = {'exit_code': 1, 'reason': str(error)}
    return runs


def softest_corner(problem: TuneProblem) -> tuple:
    """The plant corner with the lowest first-mode frequency (tip mass up, EI down).

    Returns
    -------
    (str, dict)
        Label and ``beam.*`` changes; the nominal entry when there are no corners or no
        flexible modes.
    """
    if len(problem.corners) < 2 or int(problem.base_values['plant.modes']) < 1:
        return problem.corners[0]

    def first_frequency(corner):
        values = dict(problem.base_values)
        values.update(corner[1])
        return float(ModalModel(BeamParameters.from_values(values), 1).omega[0])

    return min(problem.corners[1:], key=first_frequency)


def _confirm_job(job):
    scenario, poles, duration, plant_only = job
    return confirm_candidate(scenario, poles, duration, plant_only)


def confirm_all(scenarios: Sequence, candidates: Sequence, duration: Optional[float] = None,
                plant_only: Optional[dict] = None, workers: Optional[int] = None) -> list:
    """:func:`confirm_candidate` for every scenario and candidate, in parallel processes.

    Parameters
    ----------
    scenarios : sequence of Scenario
    candidates : sequence of (sequence of float or None)
        Flat pole lists; None runs the scenario's own gains.
    duration, plant_only
        As for :func:`confirm_candidate`.
    workers : int, optional
        Processes (default ``os.cpu_count()``).

    Returns
    -------
    list of dict
        One per candidate: scenario name -> the runs of :func:`confirm_candidate`.
    """
    jobs = [(scenario, None if poles is None else list(poles), duration, plant_only)
            for poles in candidates for scenario in scenarios]
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers <= 1 or len(jobs) <= 1:
        outcomes = [_confirm_job(job) for job in jobs]
    else:
        with ProcessPoolExecutor(min(workers, len(jobs))) as pool:
            outcomes = list(pool.map(_confirm_job, jobs))
    result = []
    for i in range(len(candidates)):
        chunk = outcomes[i * len(scenarios):(i + 1) * len(scenarios)]
        result.append({scenario.name: runs for scenario, runs in zip(scenarios, chunk)})
    return result


def ideal_target_contact(mass: float, damping: float, stiffness: float, wall_stiffness: float,
                         velocity: float, depth: float, duration: float = 5.0,
                         step: float = 1e-4) -> dict:
    """The target impedance itself against a unilateral wall: does even it bounce?

    Integrates ``M e'' + C e' + K e = -f`` exactly piecewise (semi-analytic: matrix
    exponential per step of ``step`` s) with ``e = x - x_d``, x_d a depth ``depth`` behind
    the wall at 0 and ``f = k_e x`` for x > 0, starting at the wall surface with
    ``x' = velocity``. This is what a perfect realisation of the contact target would do.

    Parameters
    ----------
    mass, damping, stiffness : float
        Target M [kg], C [N s/m], K [N/m].
    wall_stiffness : float
        k_e [N/m].
    velocity : float
        Approach velocity [m/s], > 0.
    depth : float
        x_d - x_wall [m], > 0.
    duration, step : float
        [s].

    Returns
    -------
    dict
        ``separations`` (contact losses after the first contact), ``contact_frequency``
        sqrt((K + k_e)/M) [rad/s], ``contact_damping_ratio`` C / (2 sqrt(M (K + k_e))) [-],
        ``first_separation_s`` [s] or None.
    """
    for name, value in (('mass', mass), ('wall_stiffness', wall_stiffness),
                        ('velocity', velocity), ('depth', depth), ('duration', duration),
                        ('step', step)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f'{name} must be a finite number > 0, found {value!r}')
    for name, value in (('damping', damping), ('stiffness', stiffness)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f'{name} must be a finite number >= 0, found {value!r}')

    def transition(k_wall):
        a = np.array([[0.0, 1.0], [-(stiffness + k_wall) / mass, -damping / mass]])
        b = np.array([0.0, stiffness * depth / mass])
        block = np.zeros((3, 3))
        block[:2, :2], block[:2, 2] = a, b
        E = expm(block * step)
        return E[:2, :2], E[:2, 2]

    contact, free = transition(wall_stiffness), transition(0.0)
    state = np.array([0.0, float(velocity)])
    inside, separations, first = True, 0, None
    for k in range(int(round(duration / step))):
        Ad, bd = contact if state[0] > 0.0 or (state[0] == 0.0 and state[1] > 0) else free
        state = Ad @ state + bd
        now = state[0] > 0.0
        if inside and not now:
            separations += 1
            first = first if first is not None else (k + 1) * step
        inside = now
    total = stiffness + wall_stiffness
    return {'separations': separations, 'contact_frequency': math.sqrt(total / mass),
            'contact_damping_ratio': damping / (2.0 * math.sqrt(mass * total)),
            'first_separation_s': first}


# --------------------------------------------------------------------------------------------
# Output


def _nested(values):
    nested = {}
    for name, value in values.items():
        node = nested
        parts = name.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return nested


def params_document(problem: TuneProblem, poles: Sequence) -> dict:
    """ROS parameter document (``impedance_controller: ros__parameters:``) of a tuned design.

    The controller parameters of the first gain set (the free phase) with
    ``vibration.poles`` = ``poles``; accepted by ``flexlink run --params-file``, the
    controller node and :func:`flexlink_msgs_py.params.load_params_file`.
    """
    from .settings import CONTROLLER_SPECS

    values = {}
    for spec in CONTROLLER_SPECS:
        value = problem.base_values[spec.name]
        values[spec.name] = list(value) if isinstance(value, (list, tuple)) else value
    values['vibration.poles'] = [float(p) for p in poles]
    return {'impedance_controller': {'ros__parameters': _nested(values)}}


def write_params_file(path, problem: TuneProblem, evaluation: 'Evaluation') -> None:
    """Write :func:`params_document` for ``evaluation`` to ``path``, with a header comment."""
    from pathlib import Path

    header = (f'# flexlink tune: vibration poles for {problem.name}\n'
              f'# worst-case margin {evaluation.margin_per_s:.4g} 1/s (spectral radius '
              f'{evaluation.spectral_radius:.8f}) over {len(evaluation.checked)} loops; '
              f'impedance error max {evaluation.impedance_error_max:.4g} at '
              f'{evaluation.impedance_error_frequency:.4g} rad/s\n')
    text = header + yaml.safe_dump(params_document(problem, evaluation.poles),
                                   sort_keys=False)
    Path(path).write_text(text)


def evaluation_to_dict(evaluation: 'Evaluation', with_checked: bool = True) -> dict:
    """JSON-ready dict of an :class:`Evaluation`."""
    def number(value):
        value = float(value)
        return value if math.isfinite(value) else None

    data = {'vibration_poles': [float(p) for p in evaluation.poles],
            'margin_per_s': number(evaluation.margin_per_s),
            'spectral_radius': number(evaluation.spectral_radius),
            'impedance_error_max': number(evaluation.impedance_error_max),
            'impedance_error_frequency': number(evaluation.impedance_error_frequency),
            'impedance_error_median': number(evaluation.impedance_error_median),
            'feasible': bool(evaluation.feasible), 'refused': evaluation.refused}
    if with_checked:
        data['checked'] = [dict(entry) for entry in evaluation.checked]
    return data

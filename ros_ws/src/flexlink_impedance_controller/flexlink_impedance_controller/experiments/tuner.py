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
(0, omega_0] (:func:`.closed_loop.impedance_error_peak`, nominal plant, both targets). The
problem and the evaluation of one candidate are in :mod:`.margins`, the confirmation runs in
:mod:`.tuner_confirm`; both are re-exported here.

The search is a deterministic multi-start Nelder-Mead (start points from ``seed``) in
log-coordinates of the poles, run in parallel processes; its evaluated points give a
trade-off front (impedance error against margin) whose members are confirmed by ROS-free
batch runs of the scenario (:func:`confirm_candidate`), also with the plant alone
perturbed (:func:`run_plant_perturbed`).
"""

from dataclasses import dataclass
import math
import os
from pathlib import Path
from typing import Callable, Iterable, Optional, Sequence

import numpy as np
import yaml

from flexlink_plant.model import BeamParameters, ModalModel

from flexlink_impedance_controller.experiments.defaults import (
    DEFAULT_MAX_IMPEDANCE_ERROR, DEFAULT_VARY, EXTRA_WALLS)
from flexlink_impedance_controller.experiments.margins import (
    Evaluation, MarginEvaluator, paper_poles, plant_corners, problem_for_scenarios, TuneProblem)
from flexlink_impedance_controller.experiments.tuner_confirm import (
    confirm_all, confirm_candidate, ideal_target_contact, run_plant_perturbed, softest_corner)
from flexlink_impedance_controller.experiments.workers import process_pool

__all__ = ['DEFAULT_VARY', 'EXTRA_WALLS', 'DEFAULT_MAX_IMPEDANCE_ERROR', 'TuneProblem',
           'problem_for_scenarios', 'plant_corners', 'MarginEvaluator', 'Evaluation',
           'TuneResult', 'tune', 'paper_poles', 'softest_corner', 'confirm_candidate',
           'confirm_all', 'run_plant_perturbed', 'ideal_target_contact', 'write_params_file',
           'evaluation_to_dict']

#: Bounds of |Re p| and |Im p| of the searched vibration poles [rad/s].
POLE_REAL_RANGE = (0.05, 300.0)
POLE_IMAG_RANGE = (0.01, 300.0)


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


_WORKER: dict = {}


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


def _start_points(problem: TuneProblem, n_starts: int, seed: int) -> list:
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


def _pareto_front(evaluations: Iterable, bound: float = math.inf, size: int = 6) -> tuple:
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
    front: list = []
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


def _default_bounds(bound: float) -> tuple:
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
        Bounds for the front (default :func:`_default_bounds`).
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
    bounds = _default_bounds(main) if bounds is None else tuple(float(b) for b in bounds)
    if not all(math.isfinite(b) and b > 0 for b in bounds):
        raise ValueError(f'bounds must be finite numbers > 0, found {bounds!r}')
    bounds = tuple(sorted(set(bounds) | {main}))
    starts = _start_points(problem, n_starts, seed)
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
        with process_pool(min(workers, len(jobs)), initializer=_init_worker,
                          initargs=(problem,)) as pool:
            # submit, not map: an interrupted map cancels its futures, and the pool's manager
            # then fails on them when it finds its workers ended (Python 3.11).
            futures = [pool.submit(_local_search, job) for job in jobs]
            for future in futures:
                collect(future.result())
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
    polished = [evaluator.evaluate(e.poles) for e in _pareto_front(everything)
                if e.poles != best.poles]
    if best.feasible:  # the chosen design is on the front by construction: keep it there
        polished.append(best)
    front = tuple(sorted(polished, key=lambda e: e.impedance_error_max))
    return TuneResult(problem=problem, best=best, front=front, paper=paper,
                      evaluations=len(everything), bounds=bounds)


def _nested(values):
    nested = {}
    for name, value in values.items():
        node = nested
        parts = name.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return nested


def _params_document(problem: TuneProblem, poles: Sequence) -> dict:
    """ROS parameter document (``/**/impedance_controller: ros__parameters:``) of a design.

    The controller parameters of the first gain set (the free phase) with
    ``vibration.poles`` = ``poles``; accepted by ``flexlink run --params-file``, the
    controller node in any namespace and :func:`flexlink_msgs_py.params.load_params_file`.
    """
    from flexlink_impedance_controller.design.settings import CONTROLLER_SPECS

    values = {}
    for spec in CONTROLLER_SPECS:
        value = problem.base_values[spec.name]
        values[spec.name] = list(value) if isinstance(value, (list, tuple)) else value
    values['vibration.poles'] = [float(p) for p in poles]
    return {'/**/impedance_controller': {'ros__parameters': _nested(values)}}


def write_params_file(path: str | Path, problem: TuneProblem, evaluation: 'Evaluation') -> None:
    """Write :func:`_params_document` for ``evaluation`` to ``path``, with a header comment.

    Written to a temporary file beside ``path`` and renamed: never half a file.
    """
    import os
    from pathlib import Path

    header = (f'# flexlink tune: vibration poles for {problem.name}\n'
              f'# worst-case margin {evaluation.margin_per_s:.4g} 1/s (spectral radius '
              f'{evaluation.spectral_radius:.8f}) over {len(evaluation.checked)} loops; '
              f'impedance error max {evaluation.impedance_error_max:.4g} at '
              f'{evaluation.impedance_error_frequency:.4g} rad/s\n')
    text = header + yaml.safe_dump(_params_document(problem, evaluation.poles),
                                   sort_keys=False)
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.tmp')
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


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

"""``flexlink tune`` for a law other than the sliding-mode law: what the law declares (no rclpy).

A law says what may be tuned with its ``tunable`` class attribute: parameter name -> (low,
high), each a live ``float`` parameter of its table (``parameters``) with the range inside the
parameter's own rule (:func:`tunable_ranges` checks it). The law must give its linear form
(:meth:`~.law_interface.ControlLaw.linear_form`): the margin is that of its sampled loop.

The search is that of the sliding-mode tuner on the same problem
(:func:`.margins.problem_for_scenarios`: every gain set of the scenarios, free motion and every
wall of ``validation.contact_stiffness`` plus ``--wall``, every corner of the plant
uncertainty): the tuned values replace the parameters in every gain set, and the worst-case
decay margin

    sigma = -ln(rho) / T_c,   rho = max spectral radius over every checked loop

(:func:`.law_stability_map.law_loop_radii`) is maximised by a deterministic multi-start
Nelder-Mead in coordinates scaled to [0, 1] over the ranges (start points: the scenario's
values, then ``seed``-drawn ones). There is no impedance-error bound: the realised impedance
of a general law is not modelled here.
"""

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from flexlink_msgs_py.params import ParameterError
from flexlink_plant.model import BeamParameters, modal_model

from flexlink_impedance_controller.control.law_interface import load_law
from flexlink_impedance_controller.experiments.margins import TuneProblem
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.experiments.law_stability_map import (
    gives_linear_form, law_loop_radii)

__all__ = ['tunable_ranges', 'LawEvaluation', 'LawMarginEvaluator', 'LawTuneResult',
           'tune_law', 'law_params_document', 'evaluation_dict', 'confirm_law']


def tunable_ranges(law, label: str) -> dict:
    """The law's ``tunable`` checked: name -> (low, high).

    Parameters
    ----------
    law : type
        The law's class.
    label : str
        ``controller.law = '...'``, the start of a refusal.

    Raises
    ------
    ParameterError
        One line: the law declares nothing to tune, gives no linear form, or a tunable entry
        that breaks the rule (not a live float parameter of the law, a range outside the
        parameter's own).
    """
    tunable = getattr(law, 'tunable', None) or {}
    if not tunable:
        raise ParameterError(f'{label} refused: flexlink tune tunes what a law declares '
                             f'(its tunable attribute), and {law.__name__} declares nothing '
                             'to tune')
    if not gives_linear_form(law):
        raise ParameterError(f'{label} refused: flexlink tune needs the linear form of the '
                             f'law (ControlLaw.linear_form), and {law.__name__} gives none')
    specs = law.parameters.by_name
    ranges = {}
    for name, bounds in dict(tunable).items():
        spec = specs.get(name)
        if spec is None or spec.kind is not float or spec.read_only:
            raise ParameterError(f'{label} refused: {law.__name__}.tunable names {name!r}, not '
                                 'a live float parameter of the law (its parameters table)')
        try:
            low, high = (float(v) for v in bounds)
        except (TypeError, ValueError):
            raise ParameterError(f'{label} refused: {law.__name__}.tunable[{name!r}] = '
                                 f'{bounds!r}: expected (low, high)') from None
        inside = all(spec.low is None or v >= spec.low for v in (low, high)) and all(
            spec.high is None or v <= spec.high for v in (low, high))
        if not (math.isfinite(low) and math.isfinite(high) and low < high and inside):
            raise ParameterError(f'{label} refused: {law.__name__}.tunable[{name!r}] = '
                                 f'({low!r}, {high!r}): expected low < high within {name} = '
                                 f'{spec.rule()}')
        ranges[name] = (low, high)
    return ranges


@dataclass(frozen=True)
class LawEvaluation:
    """One candidate of :func:`tune_law`.

    Attributes
    ----------
    values : dict
        The tuned parameters' values.
    margin_per_s : float
        sigma = -ln(rho) / T_c [1/s] (-inf when refused).
    spectral_radius : float
        rho, the largest over the checked loops [-] (inf when refused).
    checked : tuple of dict
        ``gains``, ``corner``, ``contact_stiffness``, ``spectral_radius`` of every loop.
    refused : str
        The law's reason when a gain set was refused ('' otherwise).
    """

    values: dict
    margin_per_s: float
    spectral_radius: float
    checked: tuple
    refused: str = ''

    @property
    def stable(self) -> bool:
        """Every checked loop's spectral radius below 1."""
        return not self.refused and self.spectral_radius < 1.0


class LawMarginEvaluator:
    """The worst-case margin of tuned values of a law (see the module docstring).

    Parameters
    ----------
    problem : TuneProblem
    ranges : dict
        :func:`tunable_ranges` of the problem's law.
    """

    def __init__(self, problem: TuneProblem, ranges: dict):
        self.problem = problem
        self.ranges = dict(ranges)
        values = problem.base_values
        self.law = load_law(values['controller.law'])
        nominal = BeamParameters.from_values(values)
        self.design_model = modal_model(nominal, values['plant.modes'])
        self.plants = []
        for label, changes in problem.corners:
            beam = BeamParameters.from_values(dict(values, **changes))
            self.plants.append((label, modal_model(beam, values['plant.modes'])))
        self.walls = (0.0,) + tuple(problem.walls)

    def evaluate(self, tuned: dict) -> LawEvaluation:
        """The margin of ``tuned`` (name -> value) in every gain set, corner and wall."""
        checked = []
        rho = 0.0
        for gains, values in self.problem.gain_sets:
            try:
                radii = law_loop_radii(self.law, dict(values, **tuned), self.design_model,
                                       [plant for _, plant in self.plants], self.walls)
            except Exception as error:  # a user's law: whatever its check raises refuses
                return LawEvaluation(dict(tuned), -math.inf, math.inf, (),
                                     f'{gains}: {" ".join(str(error).split())}')
            for (corner, _), row in zip(self.plants, radii):
                for k_e, radius in zip(self.walls, row):
                    checked.append({'gains': gains, 'corner': corner,
                                    'contact_stiffness': k_e, 'spectral_radius': radius})
                    rho = max(rho, radius)
        margin = -math.log(rho) / self.problem.period if rho > 0.0 else math.inf
        return LawEvaluation(dict(tuned), margin, rho, tuple(checked))


@dataclass(frozen=True)
class LawTuneResult:
    """Outcome of :func:`tune_law`: the best candidate, the scenario's own values, the count."""

    problem: TuneProblem
    ranges: dict
    best: LawEvaluation
    start: LawEvaluation
    evaluations: int


def tune_law(problem: TuneProblem, n_starts: int = 4, budget: int = 250,
             seed: int = 0) -> LawTuneResult:
    """Multi-start Nelder-Mead for the law's tunable values of largest worst-case margin.

    Parameters
    ----------
    problem : TuneProblem
        :func:`.margins.problem_for_scenarios` (its law: ``controller.law`` of the gain sets).
    n_starts : int
        Start points (>= 1): the scenario's values (clipped into the ranges) first.
    budget : int
        Evaluations per start (>= 10).
    seed : int
        Seed of the other start points; equal seeds give equal results.

    Raises
    ------
    ParameterError
        When the law declares nothing to tune (:func:`tunable_ranges`).
    """
    from scipy.optimize import minimize

    for name, value, low in (('n_starts', n_starts, 1), ('budget', budget, 10),
                             ('seed', seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f'{name} must be an integer >= {low}, found {value!r}')
    law_name = problem.base_values['controller.law']
    ranges = tunable_ranges(load_law(law_name), f'controller.law = {law_name!r}')
    evaluator = LawMarginEvaluator(problem, ranges)
    names = list(ranges)
    lows = np.array([ranges[n][0] for n in names])
    spans = np.array([ranges[n][1] - ranges[n][0] for n in names])

    def values_of(u):
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        return {name: float(v) for name, v in zip(names, lows + spans * u)}

    history = []

    def score(u):
        evaluation = evaluator.evaluate(values_of(u))
        history.append(evaluation)
        return 1e6 if evaluation.refused or not math.isfinite(evaluation.margin_per_s) \
            else -evaluation.margin_per_s

    first = np.clip((np.array([problem.base_values[n] for n in names]) - lows) / spans, 0.0,
                    1.0)
    rng = np.random.default_rng(seed)
    starts = [first] + [rng.uniform(0.0, 1.0, len(names)) for _ in range(n_starts - 1)]
    for start in starts:
        simplex = [start] + [np.clip(start + 0.25 * np.eye(len(names))[i], 0.0, 1.0)
                             if start[i] <= 0.75 else start - 0.25 * np.eye(len(names))[i]
                             for i in range(len(names))]
        minimize(score, start, method='Nelder-Mead',
                 options={'maxfev': int(budget), 'initial_simplex': np.array(simplex),
                          'xatol': 1e-4, 'fatol': 1e-9})
    best = max(history, key=lambda e: (not e.refused, e.margin_per_s))
    scenario_values = {n: problem.base_values[n] for n in names}
    return LawTuneResult(problem, ranges, best, evaluator.evaluate(scenario_values),
                         len(history))


def law_params_document(problem: TuneProblem, tuned: dict) -> dict:
    """ROS parameter document of the tuned values (``/**/impedance_controller``).

    The controller's and the law's own parameters of the first gain set (the free phase)
    with the tuned values; accepted by ``flexlink run --params-file``.
    """
    from flexlink_impedance_controller.control.law_parameters import controller_specs
    from flexlink_impedance_controller.experiments.tuner import _nested

    values = {}
    base = problem.base_values
    for spec in controller_specs(base['controller.law']):
        value = tuned.get(spec.name, base[spec.name])
        values[spec.name] = list(value) if isinstance(value, (list, tuple)) else value
    return {'/**/impedance_controller': {'ros__parameters': _nested(values)}}


def evaluation_dict(evaluation: LawEvaluation, with_checked: bool = True) -> dict:
    """JSON-ready dict of a :class:`LawEvaluation`."""
    def number(value):
        return value if math.isfinite(value) else None

    data = {'values': dict(evaluation.values), 'margin_per_s': number(evaluation.margin_per_s),
            'spectral_radius': number(evaluation.spectral_radius),
            'stable': evaluation.stable, 'refused': evaluation.refused}
    if with_checked:
        data['checked'] = [dict(entry) for entry in evaluation.checked]
    return data


def confirm_law(scenarios: Sequence, tuned: dict, sets: Sequence = (),
                duration: float = 40.0) -> list:
    """Batch runs of each scenario with the tuned values (``--set``): one dict each.

    ``scenario``, ``exit_code``, ``reason``, ``max_abs_command`` [rad/s^2], ``final_force_n``
    [N] (the mean of the last 10 %), ``refused_commands``.
    """
    from flexlink_impedance_controller.runs.reference_engine import run_batch

    tuned_sets = [f'{name}={value!r}' for name, value in tuned.items()]
    out = []
    for scenario in scenarios:
        try:
            result = run_batch(scenario, list(sets) + tuned_sets, duration)
        except (ParameterError, DesignError, ValueError) as error:
            out.append({'scenario': scenario.name, 'exit_code': 2,
                        'reason': ' '.join(str(error).split())})
            continue
        run = result.run
        commands = run.u[np.isfinite(run.u)]
        tail = run.force[run.force.size - max(1, run.force.size // 10):]
        out.append({'scenario': scenario.name, 'exit_code': result.exit_code,
                    'reason': result.reason,
                    'max_abs_command': (float(np.max(np.abs(commands))) if commands.size
                                        else None),
                    'final_force_n': float(np.mean(tail)),
                    'refused_commands': int(run.metadata.get('refused_commands', 0))})
    return out

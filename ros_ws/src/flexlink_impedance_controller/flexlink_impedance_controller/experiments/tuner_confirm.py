"""Confirmation of tuned vibration poles by time simulation (no rclpy).

The candidates of :func:`.tuner.tune` are confirmed by ROS-free batch runs of the scenarios
(:func:`confirm_candidate`, :func:`confirm_all`), also with the plant alone perturbed to a
corner of the uncertainty (:func:`run_plant_perturbed`, :func:`softest_corner`);
:func:`ideal_target_contact` shows what a perfect realisation of the contact target would do
(``docs/controller.md``, section 8).
"""

import math
import os
from typing import Any, Optional, Sequence, TYPE_CHECKING

import numpy as np
from scipy.linalg import expm
import yaml

from flexlink_plant.model import BeamParameters, ModalModel
from flexlink_plant.plant import PlantDiverged

from flexlink_impedance_controller.analysis.metrics import comparison_numbers, summarize
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.experiments.margins import TuneProblem
from flexlink_impedance_controller.experiments.workers import process_pool

if TYPE_CHECKING:
    from flexlink_impedance_controller.runs.data import RunData
    from flexlink_impedance_controller.scenario.schema import Scenario

__all__ = ['run_plant_perturbed', 'confirm_candidate', 'softest_corner', 'confirm_all',
           'ideal_target_contact']


def run_plant_perturbed(scenario: 'Scenario', plant_changes: dict[str, Any],
                        sets: Sequence[str] = (), duration: Optional[float] = None
                        ) -> tuple['RunData', int, str]:
    """Batch run of ``scenario`` with some plant parameters changed in the plant only.

    The controller keeps the nominal values (scenario and ``sets``) while the simulated plant
    uses ``plant_changes``: ``flexlink batch --plant-set``
    (:func:`.reference_engine.run_batch` with ``plant_sets``).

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
    from flexlink_impedance_controller.runs.reference_engine import run_batch

    if not isinstance(plant_changes, dict):
        raise TypeError(f'plant_changes must be a dict, found {type(plant_changes).__name__}')
    plant_sets = [f'{name}={value!r}' for name, value in plant_changes.items()]
    result = run_batch(scenario, sets, duration, plant_sets=plant_sets)
    return result.run, result.exit_code, result.reason


def _scenario_with_poles(scenario, poles):
    """The scenario with ``vibration.poles`` in its free and contact gains."""
    from flexlink_impedance_controller.scenario.schema import scenario_from_dict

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
    """A confirming run's exit code and reason, then its :func:`.metrics.comparison_numbers`."""
    return {'exit_code': exit_code, 'reason': reason,
            **comparison_numbers(run, summarize(run))}


def confirm_candidate(scenario: 'Scenario', poles: Optional[Sequence[float]],
                      duration: Optional[float] = None,
                      plant_only: Optional[dict[str, Any]] = None) -> dict[str, Any]:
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
    from flexlink_impedance_controller.runs.reference_engine import run_batch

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
        with process_pool(min(workers, len(jobs))) as pool:
            futures = [pool.submit(_confirm_job, job) for job in jobs]  # not map (see tune)
            outcomes = [future.result() for future in futures]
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

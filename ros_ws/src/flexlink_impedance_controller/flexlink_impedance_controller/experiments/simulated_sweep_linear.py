"""The linear sampled loop's verdict at a point of a full-scenario sweep (no rclpy).

Every point of ``flexlink sweep --simulate`` also gets the spectral radius of the linear
sampled loop that ``flexlink sweep`` maps (:class:`.stability_map.SweepEvaluator`), for the point's
own parameters: the free-phase gains in free motion and the contact gains against the wall's
spring, the larger of the two. Computed in the worker next to the nonlinear run, it is
streamed, resumed and spread over the workers with it, and the maps draw its level 1 as the
linear stability boundary.
"""

from collections import OrderedDict
from dataclasses import replace
import math
from typing import Sequence

from flexlink_msgs_py.params import ParameterError
from flexlink_plant.model import BeamParameters, modal_model

from flexlink_impedance_controller.control.law_interface import (
    DEFAULT_LAW, load_law, sampled_linear_loop)
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.runs.parameters import resolve_run, RunParameters
from flexlink_impedance_controller.scenario.schema import Scenario, ScenarioError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS, ControllerSettings

__all__ = ['LINEAR_AXES', 'linear_spectral_radius', 'point_linear_radius',
           'resolved_linear_radius']

#: Axes the linear evaluator follows: controller parameters and the wall's spring.
LINEAR_AXES = frozenset(spec.name for spec in CONTROLLER_NODE_SPECS) | {'wall.stiffness'}
#: Evaluators kept per process (one per beam, mode count, wall and gains but the impedance).
MAX_EVALUATORS = 200
_IMPEDANCE = ('impedance.mass', 'impedance.damping', 'impedance.stiffness')
_EVALUATORS: OrderedDict = OrderedDict()
#: Phase radii kept per process (:func:`_phase_radius`: one per distinct gain set and wall).
MAX_RADII = 4096
_RADII: OrderedDict = OrderedDict()


def _evaluator(beam, settings, modes, wall):
    from flexlink_impedance_controller.experiments.stability_map import SweepEvaluator

    unit_impedance = replace(settings, impedance_mass=1.0, impedance_damping=1.0,
                             impedance_stiffness=1.0)
    key = repr((beam, modes, wall, unit_impedance))
    evaluator = _EVALUATORS.get(key)
    if evaluator is None:
        evaluator = SweepEvaluator(beam, settings, modes, [wall])
        _EVALUATORS[key] = evaluator
        if len(_EVALUATORS) > MAX_EVALUATORS:
            _EVALUATORS.popitem(last=False)
    else:
        _EVALUATORS.move_to_end(key)
    return evaluator


def linear_spectral_radius(resolved: RunParameters) -> float | None:
    """Spectral radius of the linear sampled loop of a resolved run [-] (< 1: stable).

    Parameters
    ----------
    resolved : RunParameters
        What :func:`.parameters.resolve_run` gives for the point: the effective scenario, the
        plant's and the controller's values.

    Returns
    -------
    float or None
        The larger of the free phase's radius (the controller's starting values, no wall)
        and, when the scenario switches at contact, the contact phase's (its contact gains
        against the wall's stiffness); None when the wall has a damper, which the linear
        evaluator does not model. For a ``controller.law`` other than ``sliding_mode`` the
        loop of the law's linear form (:func:`.law_interface.sampled_linear_loop`), None when
        it gives none.

    Raises
    ------
    DesignError, ValueError
        When a phase has no design.
    """
    effective, plant, free = resolved.scenario, resolved.plant, resolved.controller
    if plant['wall.damping'] != 0.0:
        return None
    phases = [(free, 0.0)]
    if effective.contact_detection is not None:
        contact = dict(free)
        contact.update(effective.contact_gains)
        phases.append((contact, float(plant['wall.stiffness']) if plant['wall.enabled']
                       else 0.0))
    radii = []
    for values, wall in phases:
        radius = _phase_radius(values, wall)
        if radius is None:
            return None
        radii.append(radius)
    return max(radii)


def _phase_radius(values, wall):
    """The radius of one phase: its controller values against a wall of stiffness ``wall``.

    A pure function of ``values`` (everything that enters the design and the sampled loop:
    the beam, the modes, the period, the gains) and ``wall``; a sweep asks for the same pair
    at every point of an axis that leaves the phase unchanged (the free phase along the wall
    axis, the contact phase along a free-gain axis), so the result, or the refusal, is kept
    per process (at most :data:`MAX_RADII`).
    """
    key = (repr(sorted(values.items())), float(wall))
    found = _RADII.get(key)
    if found is None:
        try:
            found = (_designed_radius(values, wall),)
        except (DesignError, ValueError) as error:
            found = error
        _RADII[key] = found
        if len(_RADII) > MAX_RADII:
            _RADII.popitem(last=False)
    else:
        _RADII.move_to_end(key)
    if isinstance(found, Exception):
        raise found.with_traceback(None)
    return found[0]


def _designed_radius(values, wall):
    if values['controller.law'] != DEFAULT_LAW:
        return _law_radius(values, wall)
    evaluator = _evaluator(BeamParameters.from_values(values),
                           ControllerSettings.from_values(values), values['plant.modes'], wall)
    free_rho, walls, _ = evaluator.spectral_radii(*(values[n] for n in _IMPEDANCE))
    return float(walls[0] if wall > 0.0 else free_rho)


def _law_radius(values, wall):
    """The radius of a law other than the sliding-mode law: its linear form, or None."""
    import numpy as np

    law = load_law(values['controller.law'])
    model = modal_model(BeamParameters.from_values(values), values['plant.modes'])
    design = law.check(dict(values, **{'validation.strict': False}), model)[0]
    linear = law.linear_form(design, model)
    if linear is None:
        return None
    phi = sampled_linear_loop(linear, model, wall, values['control.period'],
                              values['control.delay_steps'])
    return float(np.max(np.abs(np.linalg.eigvals(phi))))


def resolved_linear_radius(resolved: RunParameters) -> float | None:
    """:func:`linear_spectral_radius` of a point's resolved run, or None where it has none.

    Returns
    -------
    float or None
        None where the point has no linear verdict: a wall damper, or a design refused.
    """
    try:
        radius = linear_spectral_radius(resolved)
    except (ParameterError, DesignError, ScenarioError, ValueError, TypeError):
        return None
    return radius if radius is None or math.isfinite(radius) else None


def point_linear_radius(scenario: Scenario, sets: Sequence[str], params_file: str | None = None
                        ) -> float | None:
    """:func:`linear_spectral_radius` of the run ``scenario`` with ``--set`` ``sets``.

    Returns
    -------
    float or None
        None where the point has no linear verdict: a wall damper, or values or a design
        refused.
    """
    try:
        resolved = resolve_run(scenario, sets, params_file, check_design=False,
                               with_text=False)
        radius = linear_spectral_radius(resolved)
    except (ParameterError, DesignError, ScenarioError, ValueError, TypeError):
        return None
    return radius if radius is None or math.isfinite(radius) else None

"""The stability map and the loop margin of a law that gives its linear form (no rclpy).

For a ``controller.law`` other than the sliding-mode law the project's linear tools close the
sampled loop of the law's :class:`~.law_interface.LinearLaw` (its gain row, and its states) with
the plant held over the control period (:func:`~.law_interface.sampled_linear_loop`):
:class:`LawSweepEvaluator` is the stability map's evaluator for such a law (the same
``spectral_radii(M, C, K)`` as :class:`.stability_map.SweepEvaluator`), :func:`law_loop_radii` the
radii of one set of values against a list of walls and plants (what ``flexlink tune`` maximises
for a law, :mod:`.law_tuner`).

The law's own ``check`` builds its design (with ``validation.strict`` false and no validation
walls, so that the map shows unstable contact loops instead of refusing them); a point where
the check refuses (for example an unstable free-motion loop) is recorded as refused with the
law's reason.
"""

import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from flexlink_plant.model import BeamParameters, modal_model, ModalModel

from flexlink_impedance_controller.control.law_interface import (
    ControlLaw, load_law, sampled_linear_loop)
from flexlink_impedance_controller.design.errors import DesignError

__all__ = ['gives_linear_form', 'law_loop_radii', 'LawSweepEvaluator']


def gives_linear_form(law: type[ControlLaw]) -> bool:
    """True when the law class overrides :meth:`~.law_interface.ControlLaw.linear_form`."""
    owner = next(klass for klass in law.__mro__ if 'linear_form' in vars(klass))
    return owner is not ControlLaw


def _spectral_radius(phi: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(phi)))) if phi.size else 0.0


def law_loop_radii(law: type[ControlLaw], values: dict[str, Any], design_model: ModalModel,
                   plants: Sequence[ModalModel], stiffnesses: Sequence[float]
                   ) -> list[list[float]]:
    """Sampled spectral radii of the law's linear loop for one set of values.

    Parameters
    ----------
    law : type
        The law's class.
    values : dict
        Every controller-node parameter (the law's own included).
    design_model : ModalModel
        The plant the law's check is given (the nominal one).
    plants : sequence of ModalModel
        The plants the loop is closed with.
    stiffnesses : sequence of float
        Wall stiffnesses k_e [N/m] (0: free motion).

    Returns
    -------
    list of list of float
        ``[plant][wall]`` radii [-].

    Raises
    ------
    DesignError
        When the law's check refuses the values, or the law gives no linear form for them.
    """
    checked = dict(values, **{'validation.strict': False, 'validation.contact_stiffness': []})
    design = law.check(checked, design_model)[0]
    period, delay = float(values['control.period']), int(values['control.delay_steps'])
    radii: list[list[float]] = []
    for plant in plants:
        linear = law.linear_form(design, plant)
        if linear is None:
            raise DesignError(f'controller.law = {values["controller.law"]!r} gives no linear '
                              'form for these values: no sampled loop to analyse')
        radii.append([_spectral_radius(sampled_linear_loop(linear, plant, float(k_e), period,
                                                           delay)) for k_e in stiffnesses])
    return radii


class LawSweepEvaluator:
    """Sampled spectral radii of a linear law for many target impedances (the map's points).

    Parameters
    ----------
    values : dict
        Every controller-node parameter; ``impedance.*`` is replaced per point.
    n_plant : int
        Plant modes of the closed loop.
    stiffnesses : sequence of float
        Wall stiffnesses k_e [N/m]; free motion is always evaluated too.
    """

    def __init__(self, values: Mapping[str, Any], n_plant: int, stiffnesses: Iterable[float]
                 ) -> None:
        self.values = dict(values)
        self.law = load_law(self.values['controller.law'])
        self.stiffnesses = tuple(float(k) for k in stiffnesses)
        for k in self.stiffnesses:
            if not (math.isfinite(k) and k >= 0.0):
                raise ValueError(f'wall stiffness must be finite and >= 0, found {k!r}')
        beam = BeamParameters.from_values(self.values)
        self.design_model = modal_model(beam, self.values['plant.modes'])
        self.plant_model = modal_model(beam, n_plant)

    def spectral_radii(self, mass: float, damping: float, stiffness: float
                       ) -> tuple[float, list[float], str]:
        """Free-motion radius, the radii for ``stiffnesses`` (NaN when refused), the reason."""
        values = dict(self.values, **{'impedance.mass': float(mass),
                                      'impedance.damping': float(damping),
                                      'impedance.stiffness': float(stiffness)})
        try:
            radii, = law_loop_radii(self.law, values, self.design_model, [self.plant_model],
                                    (0.0,) + self.stiffnesses)
        except Exception as error:  # a user's law: whatever its check raises refuses the point
            return math.nan, [math.nan] * len(self.stiffnesses), ' '.join(str(error).split())
        return radii[0], radii[1:], ''

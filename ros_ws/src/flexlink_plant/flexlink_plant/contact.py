"""The wall: its parameters, its force law and the one contact predicate (no rclpy).

The wall is a unilateral Kelvin-Voigt element at ``x_wall``. With the penetration
``delta = x - x_wall`` of the tip,

    f = k_e delta + c_e delta'   while in contact,  f = 0 otherwise,

and contact holds exactly while ``delta > 0`` and ``k_e delta + c_e delta' > 0``
(:func:`in_contact`), so the force is never negative and never jumps (with ``c_e = 0`` it is
the plain spring). The plant evaluates ``delta`` and the law ``k_e delta + c_e delta'`` as rows
on its augmented state ``[z, u, 1]`` (:func:`wall_rows`), and locates a regime change where
:func:`contact_margin` crosses zero. Derivation and event location: ``docs/plant.md``.
"""

from enum import IntEnum
import math

from typing import Callable

import numpy as np

from flexlink_msgs_py.params import typed_settings, TypedSettings

from flexlink_plant.params import WALL_TABLE

__all__ = ['Regime', 'FREE', 'CONTACT', 'WallParameters', 'wall_rows', 'in_contact',
           'contact_margin', 'contact_force', 'locate_crossing']


class Regime(IntEnum):
    """Contact regime of the tip (an int, 0 or 1, where arrays store it)."""

    FREE = 0
    CONTACT = 1


FREE, CONTACT = Regime.FREE, Regime.CONTACT


@typed_settings(WALL_TABLE)
class WallParameters(TypedSettings):
    """The wall the tip pushes against.

    Generated from :data:`flexlink_plant.params.WALL_TABLE` (defaults, units and ranges are
    declared there once); build with ``WallParameters.from_values(values)`` or
    ``WallParameters.defaults(stiffness=1000.0)``.

    Parameters
    ----------
    position : float
        Wall surface x_wall along the tip coordinate [m].
    stiffness : float
        Spring stiffness k_e [N/m].
    damping : float
        Damper c_e [N s/m].
    enabled : bool
        False removes the wall (free motion only).
    """

    position: float
    stiffness: float
    damping: float
    enabled: bool

    @property
    def active(self) -> bool:
        """True when the wall can exert a force."""
        return self.enabled and (self.stiffness > 0.0 or self.damping > 0.0)


def wall_rows(hx: np.ndarray, hv: np.ndarray, wall: WallParameters) -> tuple:
    """Penetration and force-law rows on the augmented state ``w = [z, u, 1]``.

    Parameters
    ----------
    hx, hv : ndarray, shape (m,)
        Rows of the tip position x [m] and velocity x' [m/s] on the state z.
    wall : WallParameters

    Returns
    -------
    penetration, force : ndarray, shape (m + 2,)
        ``delta = penetration @ w`` [m] and ``k_e delta + c_e delta' = force @ w`` [N] (the
        force while in contact).
    """
    if not isinstance(wall, WallParameters):
        raise TypeError(f'wall must be WallParameters, found {type(wall).__name__}')
    k_e, c_e, x_w = wall.stiffness, wall.damping, wall.position
    penetration = np.concatenate((hx, [0.0, -x_w]))
    force = np.concatenate((k_e * hx + c_e * hv, [0.0, -k_e * x_w]))
    return penetration, force


def in_contact(penetration: float, force: float) -> bool:
    """True when the tip is in contact: penetration and the force law both > 0.

    Parameters
    ----------
    penetration : float
        delta = x - x_wall [m].
    force : float
        k_e delta + c_e delta' [N] (any positive multiple of it decides the same).
    """
    return penetration > 0.0 and force > 0.0


def contact_margin(penetration: float | np.ndarray, scaled_force: float | np.ndarray
                   ) -> np.ndarray:
    """``min(delta, f / k_e)``: > 0 exactly where :func:`in_contact` holds (element-wise).

    The event function whose zero crossing is a regime change: contact begins where it
    crosses zero upwards; in contact, ``f / k_e`` alone ends it.

    Parameters
    ----------
    penetration : float or ndarray
        delta [m].
    scaled_force : float or ndarray
        Force law divided by a positive scale (k_e, or 1 for a pure damper) [m].
    """
    return np.minimum(penetration, scaled_force)


def contact_force(force: float, regime: Regime) -> float:
    """The wall force f >= 0 [N] for the force law's value ``force`` in ``regime``."""
    if regime != CONTACT:
        return 0.0
    return max(0.0, float(force))


def locate_crossing(evaluate: Callable[[float], tuple[float, float, np.ndarray]], low: float,
                    high: float, low_value: float, high_value: float, tolerance: float
                    ) -> tuple[float, np.ndarray]:
    """Time in ``[low, high]`` where a smooth event function crosses zero.

    Safeguarded Newton iteration: it starts from the chord through the bracket's end values,
    takes Newton steps with the exact time derivative while they stay inside the bracket
    (which shrinks around the sign change at every evaluation) and bisects otherwise, and it
    returns only once the bracket is narrower than ``tolerance``: a converged Newton estimate
    is confirmed by one evaluation just beyond it. Converging quadratically, a crossing costs
    about five matrix exponentials where the derivative-free Brent method took about seven
    and the state at the crossing one more.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(t)`` -> (value, time derivative, state) at ``t`` [s].
    low, high : float
        Bracket [s]; the function has opposite signs at its ends.
    low_value, high_value : float
        The function at ``low`` (exact) and an estimate of it at ``high`` (for the start).
    tolerance : float
        Accuracy of the returned time [s].

    Returns
    -------
    (float, ndarray)
        A time within ``tolerance`` of the crossing and the state ``evaluate`` gave there.
    """
    width = high - low
    ratio = low_value / (low_value - high_value) if low_value != high_value else 0.5
    t = low + width * min(max(ratio, 0.05), 0.95)
    low_sign = low_value > 0.0
    for _ in range(200):
        value, slope, state = evaluate(t)
        if value == 0.0:
            return t, state
        if (value > 0.0) == low_sign:
            low = t
        else:
            high = t
        if high - low <= tolerance:
            return t, state  # t is an end of a bracket narrower than the tolerance
        step = -value / slope if slope != 0.0 else math.inf
        if abs(step) <= 0.5 * tolerance:
            # Newton has converged: confirm with a point just beyond its estimate, which
            # closes the bracket (above) when the crossing lies in between.
            step += math.copysign(0.5 * tolerance, step)
        t = t + step
        if not (low < t < high):
            t = 0.5 * (low + high)
    # pragma: no cover - a crossing takes a handful of the 200 evaluations allowed
    raise ArithmeticError(f'no contact change located in [{low!r}, {high!r}] s')

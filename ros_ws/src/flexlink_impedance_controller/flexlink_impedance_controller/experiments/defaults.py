"""The experiments' choices and defaults that the command line shows (no numpy, no rclpy).

The stability map's parametrisations and grid (:mod:`.stability_map`, ``flexlink sweep``), the
axes of a full-scenario sweep (:mod:`.simulated_sweep`, ``flexlink sweep --simulate``) and the
tuning problem's defaults (:mod:`.margins`, ``flexlink tune``). They are declared here, in a
module that imports nothing, so that the ``flexlink`` parser (its ``--help`` texts and
choices) is built without the numerical modules that use them.
"""

from enum import Enum

__all__ = ['ImpedanceAxes', 'AXES', 'DEFAULT_STIFFNESSES', 'DEFAULT_POINTS', 'DEFAULT_RANGES',
           'DEFAULT_AXES', 'DEFAULT_VARY', 'EXTRA_WALLS', 'DEFAULT_MAX_IMPEDANCE_ERROR']


class ImpedanceAxes(str, Enum):
    """Grid parametrisations of the target impedance."""

    #: Its two real poles p1, p2 [rad/s].
    POLES = 'poles'
    #: Its stiffness K [N/m] and damping C [N s/m].
    KC = 'kc'


# --- the stability map (flexlink sweep) ------------------------------------------------------

#: The parametrisations by name.
AXES = tuple(axes.value for axes in ImpedanceAxes)
#: Wall stiffnesses of the map [N/m] (0 is free motion).
DEFAULT_STIFFNESSES = (0.0, 100.0, 1000.0, 10000.0)
#: Grid points in total (impedance points times wall stiffnesses).
DEFAULT_POINTS = 10000
#: Default axis ranges: poles p1, p2 [rad/s]; K [N/m] and C [N s/m].
DEFAULT_RANGES = {ImpedanceAxes.POLES.value: ((-80.0, -1.0), (-80.0, -1.0)),
                  ImpedanceAxes.KC.value: ((0.5, 100.0), (0.1, 10.0))}

# --- the full-scenario sweep (flexlink sweep --simulate) -------------------------------------

#: Axes when none is given: the wall's stiffness and the free-phase target stiffness.
DEFAULT_AXES = ('wall.stiffness=30:3000:log', 'impedance.stiffness=10:25')

# --- the tuning problem (flexlink tune) ------------------------------------------------------

#: Plant parameters varied by default and by how much (relative, +/-).
DEFAULT_VARY = (('beam.tip_mass', 0.1), ('beam.youngs_modulus', 0.1))
#: Walls checked besides ``validation.contact_stiffness`` [N/m].
EXTRA_WALLS = (10000.0,)
#: Default bound on the largest relative impedance error over (0, omega_0] [-].
DEFAULT_MAX_IMPEDANCE_ERROR = 1.3

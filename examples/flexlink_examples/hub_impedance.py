"""An example control law: the target impedance on the rigid-link model, from the hub.

The law one writes when the link's flexibility is ignored. With the rigid model the tip is
x_r = l theta, so the hub acceleration u = theta'' gives the tip acceleration l u. Asking the
rigid tip to obey the target impedance M e'' + C e' + K e = -f (e = x_r - x_d) gives

    u = (x_d'' - (C (l theta' - x_d') + K (l theta - x_d) + rho f) / M) / l,

a collocated PD on the hub angle (the hub is where u acts) plus the measured force, of which
the fraction rho is fed back (rho = 1 is the target impedance). The law has no states; it
reads parameters the controller already has (``impedance.*``, ``beam.length``, ``control.*``,
``validation.*``) and one of its own, ``hub_impedance.force_feedback`` (rho, live: the route
carries it for this law, ``--set hub_impedance.force_feedback=0.5``). It is linear in the
measurement, so it gives its gain row and the project's sampled-loop check accepts or refuses
its gains, free and against every ``validation.contact_stiffness``.

Run it:

    flexlink batch scenarios/case_a.yaml --set validation.strict=false \
        --set controller.law=flexlink_examples.hub_impedance:HubImpedanceLaw

(``validation.strict=false``: the check finds its contact loop unstable, see
docs/writing-a-controller.md.)
"""

import numpy as np

from flexlink_msgs_py.params import ParamTable, ParamSpec
from flexlink_impedance_controller.control.law_interface import (
    ControlLaw, LinearLaw, measurement_vector_size)
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS

__all__ = ['HubImpedanceLaw', 'HubImpedanceDesign', 'FORCE_FEEDBACK']

_READS = ('impedance.mass', 'impedance.damping', 'impedance.stiffness', 'beam.length',
          'control.period', 'control.delay_steps', 'validation.contact_stiffness',
          'validation.strict')


#: The law's own parameter (``<law name>.<parameter>``: the route carries it for this law).
FORCE_FEEDBACK = ParamSpec(
    'hub_impedance.force_feedback', float, 1.0,
    "Fraction rho of the measured contact force fed back: u = (x_d'' - (C e' + K e + rho f) "
    '/ M) / l (1: the target impedance; 0: a hub PD that ignores the force)', '', 0.0, 2.0)


class HubImpedanceDesign:
    """The gains of one accepted set of values.

    Attributes
    ----------
    mass, damping, stiffness : float
        Target impedance M [kg], C [N s/m], K [N/m].
    length : float
        Link length l [m].
    force_feedback : float
        rho, the fraction of the contact force fed back [-].
    """

    def __init__(self, mass, damping, stiffness, length, force_feedback=1.0):
        self.mass, self.damping, self.stiffness, self.length = mass, damping, stiffness, length
        self.force_feedback = force_feedback

    def linear(self, n_modes):
        """The law as a :class:`LinearLaw` for ``n_modes`` plant modes (no states)."""
        row = np.zeros(measurement_vector_size(n_modes))
        row[0] = -self.stiffness / self.mass  # theta: -K l / (M l)
        row[1] = -self.damping / self.mass  # theta'
        row[4] = -self.force_feedback / (self.mass * self.length)  # f
        return LinearLaw.static(row)


class HubImpedanceLaw(ControlLaw):
    """Target impedance on the rigid-link model, fed back from the hub (module docstring)."""

    name = 'hub_impedance'
    parameters = ParamTable(tuple(spec for spec in CONTROLLER_NODE_SPECS
                                  if spec.name in _READS) + (FORCE_FEEDBACK,))
    needs_hub_state = True
    #: What ``flexlink tune`` may choose: the force feedback fraction rho.
    tunable = {FORCE_FEEDBACK.name: (0.0, 1.0)}

    @classmethod
    def check(cls, values, plant_model):
        """The gains, and the sampled loop stable free and against every validation wall."""
        mass, damping = values['impedance.mass'], values['impedance.damping']
        if damping <= 0.0:
            raise DesignError(f'impedance.damping = {damping!r} refused by {cls.name}: must '
                              'be > 0 (the hub loop has no other damping)')
        design = HubImpedanceDesign(mass, damping, values['impedance.stiffness'],
                                    values['beam.length'], values[FORCE_FEEDBACK.name])
        return design.linear(plant_model.n_modes).checked(design, values, plant_model, cls.name)

    @classmethod
    def linear_form(cls, design, plant_model):
        """The gain row (the law has no states)."""
        return design.linear(plant_model.n_modes)

    def __init__(self, design):
        self.design = design

    def reset(self, start=None):
        """Nothing to reset: the law has no states."""

    def command(self, measurement, desired):
        """u = (x_d'' - (C e' + K e + rho f) / M) / l with e = l theta - x_d (rigid tip)."""
        d = self.design
        e = d.length * measurement.theta - desired.x_d
        e_dot = d.length * measurement.theta_dot - desired.x_d_dot
        return (desired.x_d_ddot - (d.damping * e_dot + d.stiffness * e
                                    + d.force_feedback * measurement.force) / d.mass) / d.length

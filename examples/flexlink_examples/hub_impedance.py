"""An example control law: the target impedance on the rigid-link model, from the hub.

The law one writes when the link's flexibility is ignored. With the rigid model the tip is
x_r = l theta, so the hub acceleration u = theta'' gives the tip acceleration l u. Asking the
rigid tip to obey the target impedance M e'' + C e' + K e = -f (e = x_r - x_d) gives

    u = (x_d'' - (C (l theta' - x_d') + K (l theta - x_d) + f) / M) / l,

a collocated PD on the hub angle (the hub is where u acts) plus the measured force. The law
has no states; it reads only parameters the controller already has (``impedance.*``,
``beam.length``, ``control.*``, ``validation.*``). It is linear in the measurement, so it gives
its gain row and the project's sampled-loop check accepts or refuses its gains, free and
against every ``validation.contact_stiffness``.

Run it:

    flexlink batch scenarios/case_a.yaml --set validation.strict=false \
        --set controller.law=flexlink_examples.hub_impedance:HubImpedanceLaw

(``validation.strict=false``: the check finds its contact loop unstable, see
docs/writing-a-controller.md.)
"""

import numpy as np

from flexlink_msgs_py.params import ParamTable
from flexlink_impedance_controller.control.law_interface import (
    ControlLaw, LinearLaw, measurement_vector_size)
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS

__all__ = ['HubImpedanceLaw', 'HubImpedanceDesign']

_READS = ('impedance.mass', 'impedance.damping', 'impedance.stiffness', 'beam.length',
          'control.period', 'control.delay_steps', 'validation.contact_stiffness',
          'validation.strict')


class HubImpedanceDesign:
    """The gains of one accepted set of values.

    Attributes
    ----------
    mass, damping, stiffness : float
        Target impedance M [kg], C [N s/m], K [N/m].
    length : float
        Link length l [m].
    """

    def __init__(self, mass, damping, stiffness, length):
        self.mass, self.damping, self.stiffness, self.length = mass, damping, stiffness, length

    def linear(self, n_modes):
        """The law as a :class:`LinearLaw` for ``n_modes`` plant modes (no states)."""
        row = np.zeros(measurement_vector_size(n_modes))
        row[0] = -self.stiffness / self.mass  # theta: -K l / (M l)
        row[1] = -self.damping / self.mass  # theta'
        row[4] = -1.0 / (self.mass * self.length)  # f
        return LinearLaw.static(row)


class HubImpedanceLaw(ControlLaw):
    """Target impedance on the rigid-link model, fed back from the hub (module docstring)."""

    name = 'hub_impedance'
    parameters = ParamTable(tuple(spec for spec in CONTROLLER_NODE_SPECS
                                  if spec.name in _READS))
    needs_hub_state = True

    @classmethod
    def check(cls, values, plant_model):
        """The gains, and the sampled loop stable free and against every validation wall."""
        mass, damping = values['impedance.mass'], values['impedance.damping']
        if damping <= 0.0:
            raise DesignError(f'impedance.damping = {damping!r} refused by {cls.name}: must '
                              'be > 0 (the hub loop has no other damping)')
        design = HubImpedanceDesign(mass, damping, values['impedance.stiffness'],
                                    values['beam.length'])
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
        """u = (x_d'' - (C e' + K e + f) / M) / l with e = l theta - x_d (rigid tip)."""
        d = self.design
        e = d.length * measurement.theta - desired.x_d
        e_dot = d.length * measurement.theta_dot - desired.x_d_dot
        return (desired.x_d_ddot
                - (d.damping * e_dot + d.stiffness * e + measurement.force) / d.mass) / d.length

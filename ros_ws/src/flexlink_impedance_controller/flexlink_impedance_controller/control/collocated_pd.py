"""Baseline law: a collocated hub PD under a rigid-model impedance outer loop (no rclpy).

The law a control engineer designs when the link's flexibility is ignored
(``docs/baseline-collocated.md`` derives it and reports how it does on this link). With the
rigid model the tip is ``x = l theta`` and the input is the hub acceleration ``u = theta''``.

Outer loop (admittance): the reference tip ``x_r`` obeys the target impedance driven by the
measured force,

    M (x_r'' - x_d'') + C (x_r' - x_d') + K (x_r - x_d) = -f,

advanced with forward Euler over the control period (``x_r``, ``x_r'`` are the law's states,
the same discretisation as the sliding-mode law's states).

Inner loop (collocated, on the hub): ``theta_r = x_r / l`` tracked with the hub PD of
bandwidth ``omega_h`` and damping ratio ``zeta_h`` and the reference acceleration fed forward,

    u = theta_r'' + 2 zeta_h omega_h (theta_r' - theta') + omega_h^2 (theta_r - theta).

On the rigid model the hub error obeys ``eps'' + 2 zeta_h omega_h eps' + omega_h^2 eps = 0``,
so the tip follows ``x_r`` and realises the target impedance. The law is linear in the
measurement: its :class:`~.law_interface.LinearLaw` gives the project's sampled-loop check.
"""

import math
from typing import Any, Mapping, Optional

import numpy as np
from numpy.typing import NDArray

from flexlink_msgs_py.params import ParamTable
from flexlink_plant.model import ModalModel

from flexlink_impedance_controller.control.law_interface import (
    CompiledForm, CompiledInstant, CompiledKind, ControlLaw, Desired, LinearLaw,
    LinearLoopAnalysis, Measurement, measurement_vector_size)
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS

__all__ = ['CollocatedImpedanceLaw', 'CollocatedDesign', 'COLLOCATED_LAW', 'COMPILED_GAINS']

#: Slots of :attr:`CompiledForm.gains` of the law (``runs/compiled_laws.py`` reads them).
COMPILED_GAINS = ('M', 'C', 'K', 'k_p', 'k_d', 'l', 'T')

#: The built-in name of this law (``controller.law``).
COLLOCATED_LAW = 'collocated_pd'

_READS = ('impedance.mass', 'impedance.damping', 'impedance.stiffness',
          'collocated.bandwidth', 'collocated.damping_ratio', 'beam.length',
          'control.period', 'control.delay_steps', 'validation.contact_stiffness',
          'validation.strict')


class CollocatedDesign:
    """The gains of one accepted set of values.

    Attributes
    ----------
    mass, damping, stiffness : float
        Target impedance M [kg], C [N s/m], K [N/m].
    k_p, k_d : float
        Hub PD gains omega_h^2 [1/s^2] and 2 zeta_h omega_h [1/s].
    length : float
        Link length l [m].
    period : float
        Control period T [s].
    """

    def __init__(self, values: Mapping[str, Any]) -> None:
        self.mass = float(values['impedance.mass'])
        self.damping = float(values['impedance.damping'])
        self.stiffness = float(values['impedance.stiffness'])
        omega, zeta = values['collocated.bandwidth'], values['collocated.damping_ratio']
        self.k_p = float(omega) ** 2
        self.k_d = 2.0 * float(zeta) * float(omega)
        self.length = float(values['beam.length'])
        self.period = float(values['control.period'])

    def linear(self, n_modes: int) -> LinearLaw:
        """The law as a :class:`LinearLaw` (states ``[x_r, x_r']``, x_d = 0)."""
        M, C, K, T, length = self.mass, self.damping, self.stiffness, self.period, self.length
        size = measurement_vector_size(n_modes)
        A = np.array([[1.0, T], [-T * K / M, 1.0 - T * C / M]])
        B = np.zeros((2, size))
        B[1, 4] = -T / M  # the force drives x_r''
        # u = x_r''/l + k_d (x_r'/l - theta') + k_p (x_r/l - theta),
        # x_r'' = -(C x_r' + K x_r + f)/M
        C_row = np.array([(self.k_p - K / M) / length, (self.k_d - C / M) / length])
        D = np.zeros(size)
        D[0], D[1], D[4] = -self.k_p, -self.k_d, -1.0 / (M * length)
        return LinearLaw(A, B, C_row, D)


class CollocatedImpedanceLaw(ControlLaw):
    """Collocated hub PD under a rigid-model impedance outer loop (module docstring)."""

    name = COLLOCATED_LAW
    parameters = ParamTable(tuple(spec for spec in CONTROLLER_NODE_SPECS
                                  if spec.name in _READS))
    needs_hub_state = True
    #: ``flexlink tune`` chooses the hub loop (:mod:`.law_tuner`).
    tunable = {'collocated.bandwidth': (2.0, 300.0), 'collocated.damping_ratio': (0.1, 5.0)}

    @classmethod
    def check(cls, values: Mapping[str, Any], plant_model: ModalModel
              ) -> tuple[CollocatedDesign, LinearLoopAnalysis, list[str]]:
        """The gains, then the sampled loop free and against every validation wall."""
        if values['control.delay_steps']:
            raise DesignError(f'control.delay_steps = {values["control.delay_steps"]} refused '
                              f'by {cls.name}: the law does not predict (use 0)')
        design = CollocatedDesign(values)
        return design.linear(plant_model.n_modes).checked(design, values, plant_model, cls.name)

    @classmethod
    def linear_form(cls, design: CollocatedDesign, plant_model: ModalModel) -> LinearLaw:
        """:meth:`CollocatedDesign.linear` for the plant's modes."""
        return design.linear(plant_model.n_modes)

    def __init__(self, design: CollocatedDesign) -> None:
        self.design = design
        self._x_r = self._x_r_dot = math.nan
        self._last = dict.fromkeys(('s', 'impedance_error', 'eta'), math.nan)

    def reset(self, start: Optional[Measurement] = None) -> None:
        """Start the reference at the rigid tip of ``start`` (l theta, l theta')."""
        if start is None:
            self._x_r = self._x_r_dot = math.nan
            return
        self._x_r = self.design.length * float(start.theta)
        self._x_r_dot = self.design.length * float(start.theta_dot)

    def command(self, measurement: Measurement, desired: Desired) -> float:
        """u of this instant; then the reference advances one period (forward Euler)."""
        d = self.design
        if math.isnan(self._x_r):  # not reset with a start (used outside the core)
            self.reset(measurement)
        x_r, x_r_dot = self._x_r, self._x_r_dot
        e_r, e_r_dot = x_r - desired.x_d, x_r_dot - desired.x_d_dot
        x_r_ddot = desired.x_d_ddot - (d.damping * e_r_dot + d.stiffness * e_r
                                       + measurement.force) / d.mass
        length = d.length
        u = (x_r_ddot / length + d.k_d * (x_r_dot / length - measurement.theta_dot)
             + d.k_p * (x_r / length - measurement.theta))
        if math.isfinite(u):
            self._x_r = x_r + d.period * x_r_dot
            self._x_r_dot = x_r_dot + d.period * x_r_ddot
            # The realised impedance error of the measured tip against the target, with the
            # reference's acceleration as e'' (the rigid model's).
            e, e_dot = measurement.x - desired.x_d, measurement.x_dot - desired.x_d_dot
            self._last = {'s': math.nan, 'eta': math.nan,
                          'impedance_error': d.mass * (x_r_ddot - desired.x_d_ddot)
                          + d.damping * e_dot + d.stiffness * e + measurement.force}
        return u

    def retune(self, design: CollocatedDesign) -> dict[str, Any]:
        """New gains; the reference x_r, x_r' goes on continuous (not the command)."""
        self.design = design
        return {'bumpless': False}

    def state(self) -> dict[str, float]:
        """``impedance_error`` M (x_r'' - x_d'') + C e' + K e + f [N]; no s, eta."""
        return dict(self._last)

    def compiled_form(self) -> CompiledForm:
        """The gains (:data:`COMPILED_GAINS`); no matrix, no predictor."""
        d = self.design
        gains = np.array([d.mass, d.damping, d.stiffness, d.k_p, d.k_d, d.length, d.period])
        return CompiledForm(CompiledKind.COLLOCATED_PD, gains, np.zeros((1, 1)), None, 0)

    def running_state(self) -> NDArray[np.float64]:
        """``[x_r, x_r']``: the reference tip [m] and its rate [m/s]."""
        return np.array([self._x_r, self._x_r_dot])

    def resume(self, state: NDArray[np.float64], last: CompiledInstant) -> None:
        """The reference ``state`` and the impedance error of ``last``."""
        self._x_r, self._x_r_dot = (float(value) for value in state)
        self._last = {'s': math.nan, 'eta': math.nan, 'impedance_error': last.outputs[1]}

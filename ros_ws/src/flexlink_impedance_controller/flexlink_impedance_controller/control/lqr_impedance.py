"""Baseline law: an LQR impedance design on the full sampled model (no rclpy).

The flexible-link literature's answer to the collocated baseline's contact instability
(``docs/baseline-lqr.md`` derives it and reports how it does on this link): every modal
coordinate and rate is measured, so a state feedback designed on the full flexible model can
damp the modes that the force feedback would otherwise destabilise.

The target impedance ``M e'' + C e' + K e = -f`` (``e = x - x_d``) is written with the
impedance integral ``eta`` of the sliding-mode law,

    eta' = K e + f,        epsilon = M e' + C e + eta,

so that ``epsilon`` constant is the target (its derivative is ``M e'' + C e' + K e + f``).
The law is the discrete LQR of the plant held over the control period (in free motion, the
exact zero-order hold of :func:`~.closed_loop.plant_hold`) augmented with ``eta`` (forward
Euler, as the sliding-mode law), minimising

    sum_k  W_imp epsilon_k^2 + W_mode sum_i (omega_i^2 q_i^2 + q_i'^2)_k + u_k^2,

(the impedance error, the modes' energy, the command) with ``W_imp`` :data:`IMPEDANCE_WEIGHT`,
``W_mode`` :data:`MODE_ENERGY_WEIGHT` (fixed design constants, not parameters; chosen in
``docs/baseline-lqr.md``). Its command on the error coordinates (the rigid reference
``theta_d = x_d / l``, the modes at rest) is

    u = x_d'' / l - K_p (p - p_d) - k_eta eta,   p - p_d = [theta - x_d/l, theta' - x_d'/l,
                                                             q_1, q_1', ..., q_N, q_N'].

At rest in contact ``eta`` stops only where ``K e + f = 0``: the steady state of eqs. 69-71.
The law is linear in the measurement: its :class:`~.law_interface.LinearLaw` gives the
project's sampled-loop check.
"""

import math
from typing import Any, Mapping, Optional

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are

from flexlink_msgs_py.params import ParamTable
from flexlink_plant.model import ModalModel

from flexlink_impedance_controller.design.closed_loop import interleaved_plant, plant_hold
from flexlink_impedance_controller.control.law_interface import (
    bumpless_state, CompiledForm, CompiledInstant, CompiledKind, ControlLaw, Desired, LinearLaw,
    LinearLoopAnalysis, Measurement, measurement_vector_size)
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS

__all__ = ['LqrImpedanceLaw', 'LqrImpedanceDesign', 'LQR_LAW', 'IMPEDANCE_WEIGHT',
           'MODE_ENERGY_WEIGHT', 'lqr_gains', 'COMPILED_GAINS']

#: Slots of :attr:`CompiledForm.gains` of the law (``runs/compiled_laws.py`` reads them).
COMPILED_GAINS = ('M', 'C', 'K', 'l', 'T', 'k_eta')

#: The built-in name of this law (``controller.law``).
LQR_LAW = 'lqr_impedance'
#: Weight of the impedance error epsilon^2 [(rad/s^2)^2 / (N s)^2].
IMPEDANCE_WEIGHT = 1.0e4
#: Weight of each mode's energy omega_i^2 q_i^2 + q_i'^2 [(rad/s^2)^2 / (m kg^0.5 / s)^2].
MODE_ENERGY_WEIGHT = 1.0e5

_READS = ('impedance.mass', 'impedance.damping', 'impedance.stiffness', 'beam.length',
          'control.period', 'control.delay_steps', 'validation.contact_stiffness',
          'validation.strict')


def lqr_gains(plant_model: ModalModel, mass: float, damping: float, stiffness: float,
              period: float, impedance_weight: float = IMPEDANCE_WEIGHT,
              mode_weight: float = MODE_ENERGY_WEIGHT) -> tuple[np.ndarray, float]:
    """The LQR gains on ``w = [p, eta]`` (module docstring).

    Parameters
    ----------
    plant_model : ModalModel
    mass, damping, stiffness : float
        Target impedance M [kg], C [N s/m], K [N/m].
    period : float
        Control period T [s].
    impedance_weight, mode_weight : float
        W_imp, W_mode.

    Returns
    -------
    (ndarray, float)
        ``K_p`` on the interleaved plant state p and ``k_eta`` on eta: ``u = -K_p p - k_eta
        eta`` (x_d = 0).

    Raises
    ------
    DesignError
        When the Riccati equation has no stabilising solution.
    """
    _, _, _, Cx, Cv = interleaved_plant(plant_model)
    Ad, Bd = plant_hold(plant_model, 0.0, period)
    n = Ad.shape[0]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = Ad
    A[n, :n] = period * stiffness * Cx
    A[n, n] = 1.0
    B = np.zeros((n + 1, 1))
    B[:n, 0] = Bd
    epsilon = np.zeros(n + 1)
    epsilon[:n] = mass * Cv + damping * Cx
    epsilon[n] = 1.0
    Q = impedance_weight * np.outer(epsilon, epsilon)
    for i, omega in enumerate(plant_model.omega):
        Q[2 + 2 * i, 2 + 2 * i] += mode_weight * float(omega) ** 2
        Q[3 + 2 * i, 3 + 2 * i] += mode_weight
    try:
        P = solve_discrete_are(A, B, Q, np.eye(1))
    except (np.linalg.LinAlgError, ValueError) as error:
        raise DesignError(f'{LQR_LAW}: no stabilising LQR gain for M = {mass:g} kg, C = '
                          f'{damping:g} N s/m, K = {stiffness:g} N/m ({error})') from None
    gains = (B.T @ P @ A).ravel() / (1.0 + float((B.T @ P @ B)[0, 0]))
    return gains[:n].copy(), float(gains[n])


class LqrImpedanceDesign:
    """The gains of one accepted set of values.

    Attributes
    ----------
    mass, damping, stiffness : float
        Target impedance M [kg], C [N s/m], K [N/m].
    length, period : float
        Link length l [m], control period T [s].
    k_p : ndarray, shape (2N + 2,)
        Gains on ``p - p_d`` (interleaved order) [rad/s^2 per unit of each state].
    k_eta : float
        Gain on eta [rad/s^2 / (N s)].
    """

    def __init__(self, values: Mapping[str, Any], plant_model: ModalModel) -> None:
        self.mass = float(values['impedance.mass'])
        self.damping = float(values['impedance.damping'])
        self.stiffness = float(values['impedance.stiffness'])
        self.length = float(values['beam.length'])
        self.period = float(values['control.period'])
        self.n_modes = int(plant_model.n_modes)
        self.k_p, self.k_eta = lqr_gains(plant_model, self.mass, self.damping, self.stiffness,
                                         self.period)

    def linear(self, n_modes: int) -> LinearLaw:
        """The law as a :class:`LinearLaw` (state eta, x_d = 0)."""
        if n_modes != self.n_modes:
            raise DesignError(f'{LQR_LAW}: designed for {self.n_modes} plant modes, not '
                              f'{n_modes}')
        size = measurement_vector_size(n_modes)
        D = np.zeros(size)
        D[0], D[1] = -self.k_p[0], -self.k_p[1]
        D[5:5 + n_modes] = -self.k_p[2::2]
        D[5 + n_modes:] = -self.k_p[3::2]
        B = np.zeros((1, size))
        B[0, 2], B[0, 4] = self.period * self.stiffness, self.period
        return LinearLaw(np.ones((1, 1)), B, np.array([-self.k_eta]), D)

    def command_without_eta(self, measurement: Measurement, desired: Desired) -> float:
        """``x_d'' / l - K_p (p - p_d)`` [rad/s^2]."""
        length = self.length
        error = np.empty(2 + 2 * self.n_modes)
        error[0] = measurement.theta - desired.x_d / length
        error[1] = measurement.theta_dot - desired.x_d_dot / length
        error[2::2] = measurement.q
        error[3::2] = measurement.q_dot
        return desired.x_d_ddot / length - float(self.k_p @ error)


class LqrImpedanceLaw(ControlLaw):
    """LQR impedance design on the full sampled model (module docstring)."""

    name = LQR_LAW
    parameters = ParamTable(tuple(spec for spec in CONTROLLER_NODE_SPECS
                                  if spec.name in _READS))
    needs_hub_state = True
    starts_from_measurement = False  # eta starts at zero, as the sliding-mode law's

    @classmethod
    def check(cls, values: Mapping[str, Any], plant_model: ModalModel
              ) -> tuple['LqrImpedanceDesign', LinearLoopAnalysis, list[str]]:
        """The LQR gains, then the sampled loop free and against every validation wall."""
        if values['control.delay_steps']:
            raise DesignError(f'control.delay_steps = {values["control.delay_steps"]} refused '
                              f'by {cls.name}: the law does not predict (use 0)')
        design = LqrImpedanceDesign(values, plant_model)
        return design.linear(plant_model.n_modes).checked(design, values, plant_model, cls.name)

    @classmethod
    def linear_form(cls, design: Any, plant_model: ModalModel) -> Optional[LinearLaw]:
        """:meth:`LqrImpedanceDesign.linear` for the plant's modes."""
        linear: LinearLaw = design.linear(plant_model.n_modes)
        return linear

    def __init__(self, design: LqrImpedanceDesign) -> None:
        self.design = design
        self.reset()

    def reset(self, start: Optional[Measurement] = None) -> None:
        """eta = 0."""
        self._eta = 0.0
        # (measurement, desired, u) of the last instant
        self._last: Optional[tuple[Measurement, Desired, float]] = None
        self._state = dict.fromkeys(('s', 'impedance_error', 'eta'), math.nan)

    def command(self, measurement: Measurement, desired: Desired) -> float:
        """u of this instant; then eta advances one period (forward Euler)."""
        d = self.design
        u = d.command_without_eta(measurement, desired) - d.k_eta * self._eta
        if math.isfinite(u):
            e = measurement.x - desired.x_d
            e_dot = measurement.x_dot - desired.x_d_dot
            epsilon = d.mass * e_dot + d.damping * e + self._eta
            self._state = {'s': epsilon / d.mass, 'impedance_error': math.nan,
                           'eta': self._eta}
            self._last = (measurement, desired, u)
            self._eta += d.period * (d.stiffness * e + measurement.force)
        return u

    def retune(self, design: Any) -> dict[str, Any]:
        """New gains; eta chosen so that the last measurement gives the last command."""
        last = self._last
        self.design = design
        if last is None:
            return {'bumpless': False}
        measurement, desired, u = last
        # eta has already advanced past the last instant: the command that instant would
        # have had with the new gains is matched, and eta then advances as it did.
        advance = self._eta - self._state['eta']
        self._eta = bumpless_state(u, design.command_without_eta(measurement, desired),
                                   -design.k_eta, 'eta') + advance
        return {'bumpless': True}

    def state(self) -> dict[str, float]:
        """``s`` = epsilon / M [m/s] and ``eta`` [N s] of the last step; no impedance_error."""
        return dict(self._state)

    def compiled_form(self) -> CompiledForm:
        """The gains (:data:`COMPILED_GAINS`) and ``K_p`` as the one row of the matrix."""
        d = self.design
        gains = np.array([d.mass, d.damping, d.stiffness, d.length, d.period, d.k_eta])
        return CompiledForm(CompiledKind.LQR_IMPEDANCE, gains,
                            np.ascontiguousarray(d.k_p.reshape(1, -1)), None, d.n_modes)

    def running_state(self) -> NDArray[np.float64]:
        """``[eta]``: the impedance integral [N s]."""
        return np.array([self._eta])

    def resume(self, state: NDArray[np.float64], last: CompiledInstant) -> None:
        """eta = ``state[0]`` after the instant ``last``, kept for :meth:`retune`."""
        self._eta = float(state[0])
        s, _, eta = last.outputs
        self._state = {'s': s, 'impedance_error': math.nan, 'eta': eta}
        self._last = (last.measurement, last.desired, float(last.command))

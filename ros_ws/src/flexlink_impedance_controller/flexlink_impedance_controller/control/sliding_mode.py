"""Discrete-time sliding-mode impedance law (docs/controller.md, section 4; no rclpy).

Run once per control period T_c. At step k, from the measurements and the controller states
eta_k (impedance integral) and sigma_k (integral of s):

    z_k = [eta_k, e_k, e_k', q_1, q_1', ..., q_n, q_n'],  e = x - x_d,  s_k = C z_k
    u_k = -(C B)^-1 [C (A z_k + B_f f_k) - C_3 x_d'' + k sat(s_k/phi) + alpha s_k
                     + beta sigma_k]

u_k is held over the period (zero-order hold, applied by the plant). Then the states advance
with forward Euler, eta_{k+1} = eta_k + T_c (K e_k + f_k), sigma_{k+1} = sigma_k + T_c s_k:
the same discretisation as
:func:`flexlink_impedance_controller.design.closed_loop.sampled_closed_loop`,
so the analysed sampled loop is the loop that runs.

With ``control.delay_steps = 1`` the command of step k is applied one period later, over
``[t_{k+1}, t_{k+2})``, and the plant holds u_{k-1} over ``[t_k, t_{k+1})``. The law then runs
on the state it predicts for ``t_{k+1}`` (:mod:`.predictor`: the design model advanced over
the period with u_{k-1}, f_k and x_d''_k held) and on the reference extrapolated to
``t_{k+1}`` (``x_d + T x_d' + T^2 x_d'' / 2``, ``x_d' + T x_d''``); its states advance with the
predicted e and s, as
:func:`flexlink_impedance_controller.design.closed_loop.assemble_sampled_loop`
analyses it. ``u_{k-1}`` is the law's own previous command (0 before the first, as the plant
holds 0 before any command).

Speed: inputs of the expected types (float scalars, 1-D float64 arrays) are checked with one
finiteness test of a sum that is non-finite whenever an input is; anything else, or a sum that
overflows, goes through the full per-argument validation. ``C z``, ``C A z`` and the e'' row of
the design model are one stacked matrix-vector product.
"""

import copy
import math
import numbers
from typing import Any, Mapping, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexlink_msgs_py.params import ParamTable
from flexlink_plant.model import BeamParameters, ModalModel

from flexlink_impedance_controller.control.law_interface import (
    CompiledForm, CompiledInstant, CompiledKind, ControlLaw, DEFAULT_LAW, Desired, LinearLaw,
    Measurement, measurement_vector_size)
from flexlink_impedance_controller.design.acceptance import check_design
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.surface import SurfaceDesign
from flexlink_impedance_controller.design.closed_loop import DesignAnalysis
from flexlink_impedance_controller.design.predictor import one_step_predictor, OneStepPredictor
from flexlink_impedance_controller.design.settings import CONTROLLER_SPECS, ControllerSettings

__all__ = ['SlidingModeLaw', 'saturation', 'STATE_KEYS', 'COMPILED_GAINS']

#: Slots of :attr:`CompiledForm.gains` of the law (``runs/compiled_laws.py`` reads them).
COMPILED_GAINS = ('C B_f', 'C_3', 'k', 'phi', 'alpha', 'beta', 'C B', 'B_2', 'B_f2', 'M', 'C',
                  'K', 'T')

#: Keys of :meth:`SlidingModeLaw.state`, in the order of :meth:`SlidingModeLaw.last_step`.
STATE_KEYS = ('s', 'impedance_error', 'eta', 'u', 'e', 'x_d', 'sigma')

_FAST_SCALARS = (float, np.float64)
_FLOAT64 = np.dtype(np.float64)


def saturation(value: float) -> float:
    """sat(v) = v for |v| <= 1, sign(v) otherwise (the paper's eq. 66)."""
    return max(-1.0, min(1.0, value))


def _finite_float(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f'{name} must be a real number, found {type(value).__name__} '
                        f'{value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, found {value!r}')
    return value


def _modal_vector(value: ArrayLike, name: str, minimum: int) -> NDArray[np.float64]:
    array = np.asarray(value, dtype=float)
    if array.ndim != 1:
        raise ValueError(f'{name} must be 1-D with at least {minimum} entries, found shape '
                         f'{array.shape}')
    if array.size < minimum:
        raise ValueError(f'{name} must have at least design.modes = {minimum} entries, found '
                         f'{array.size}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be finite, found {array!r}')
    return array


class SlidingModeLaw(ControlLaw):
    """Sliding-mode impedance law for one design: the paper's, the built-in ``sliding_mode``.

    One implementation of :class:`~flexlink_impedance_controller.control.law_interface.ControlLaw`:
    :meth:`check` is the project's design check
    (:func:`~flexlink_impedance_controller.design.acceptance.check_design`), :meth:`command` is
    :meth:`compute`, :meth:`retune` the bumpless :meth:`redesign`.

    Parameters
    ----------
    design : SurfaceDesign
        From :func:`flexlink_impedance_controller.design.surface.design_surface`.
    """

    name = DEFAULT_LAW
    parameters = ParamTable(tuple(spec for spec in CONTROLLER_SPECS if spec.name.startswith(
        ('impedance.', 'vibration.', 'reaching.', 'design.', 'control.', 'validation.'))))
    needs_hub_state = False
    starts_from_measurement = False  # eta and sigma start at zero

    def __init__(self, design: SurfaceDesign) -> None:
        self._set_design(design)
        self.reset()

    @classmethod
    def check(cls, values: Mapping[str, Any], plant_model: ModalModel
              ) -> tuple[SurfaceDesign, DesignAnalysis, list[str]]:
        """The design check
        (:func:`~flexlink_impedance_controller.design.acceptance.check_design`)."""
        return check_design(BeamParameters.from_values(values),
                            ControllerSettings.from_values(values), plant_model)

    @classmethod
    def linear_form(cls, design: SurfaceDesign, plant_model: ModalModel) -> Optional[LinearLaw]:
        """The law in its linear region (|s| <= phi) as a ``LinearLaw``, delay 0 only.

        ``u = G z + g_f f + g_sigma sigma`` (:meth:`.surface.SurfaceDesign.linear_gains`) with
        ``z = [eta, x, x', q_1, q_1', ..., q_n, q_n']`` at x_d = 0 and the states
        ``[eta, sigma]``, ``eta+ = eta + T (K x + f)``, ``sigma+ = sigma + T C z``: the loop of
        :func:`~flexlink_impedance_controller.design.closed_loop.assemble_sampled_loop`.

        Returns
        -------
        LinearLaw or None
            None with ``control.delay_steps = 1`` (the law then runs on its prediction).
        """
        st = design.settings
        if st.control_delay_steps:
            return None
        n, N, T = design.n_design, plant_model.n_modes, st.control_period
        gains = design.linear_gains()
        G, C = np.asarray(gains['G'], dtype=float), np.asarray(design.C, dtype=float)

        def on_measurement(row: NDArray[np.float64]) -> NDArray[np.float64]:
            """A row on z[1:] = [x, x', q_1, q_1', ...] as a row on the measurement vector."""
            out = np.zeros(measurement_vector_size(N))
            out[2], out[3] = row[0], row[1]
            out[5:5 + n] = row[2::2]
            out[5 + N:5 + N + n] = row[3::2]
            return out

        D = on_measurement(G[1:])
        D[4] = gains['g_f']
        B = np.zeros((2, D.size))
        B[0, 2], B[0, 4] = T * st.impedance_stiffness, T
        B[1] = T * on_measurement(C[1:])
        A = np.array([[1.0, 0.0], [T * C[0], 1.0]])
        return LinearLaw(A, B, np.array([G[0], gains['g_sigma']]), D)

    def command(self, measurement: Measurement, desired: Desired) -> float:
        """:meth:`compute` on a :class:`~.law_interface.Measurement` and a ``Desired``."""
        return self.compute(measurement.x, measurement.x_dot, measurement.q,
                            measurement.q_dot, measurement.force, desired.x_d,
                            desired.x_d_dot, desired.x_d_ddot)

    def retune(self, design: SurfaceDesign) -> dict[str, Any]:
        """:meth:`redesign` (bumpless)."""
        return self.redesign(design)

    def _set_design(self, design: SurfaceDesign) -> None:
        if not isinstance(design, SurfaceDesign):
            raise TypeError(f'design must be a SurfaceDesign, found {type(design).__name__}')
        self.design = design
        st = design.settings
        self._C = np.asarray(design.C, dtype=float)
        self._CA = self._C @ design.A
        self._CBf = float(self._C @ design.B_f)
        self._C3 = float(self._C[2])
        self._cb = float(design.CB)
        self._k = st.reaching_k
        self._alpha = st.reaching_alpha
        self._beta = st.reaching_beta
        self._phi = st.reaching_boundary_layer
        self._period = st.control_period
        self._n = design.n_design
        self._M, self._D, self._K = (st.impedance_mass, st.impedance_damping,
                                     st.impedance_stiffness)
        # One product gives s = C z, C A z and the design model's e'' row A[2] z.
        self._rows = np.vstack([self._C, self._CA, np.asarray(design.A[2], dtype=float)])
        self._B2 = float(design.B[2])
        self._Bf2 = float(design.B_f[2])
        self._delay = st.control_delay_steps
        # The one-step predictor of the design model (delay 1 only).
        self._predictor: OneStepPredictor | None = (one_step_predictor(design) if self._delay
                                                    else None)

    @property
    def delay_steps(self) -> int:
        """``control.delay_steps``: periods between the measurements and the command's use."""
        return self._delay

    @property
    def period(self) -> float:
        """Control period T_c [s]."""
        return self._period

    def reset(self, start: Optional[Measurement] = None) -> None:
        """Zero the controller states (eta, integral of s) and forget the last step.

        ``start`` (the first measurement) is not used: the law starts from zero states.
        """
        self._eta = 0.0
        self._sigma = 0.0
        # (x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot) of the last step, or None.
        self._last_inputs: tuple[Any, ...] | None = None
        self._last: tuple[float, ...] = (0.0,) * len(STATE_KEYS)
        self._previous_u = 0.0  # the command held now (delay 1): the plant starts on 0

    def _z(self, eta: float, x: float, x_dot: float, q: NDArray[np.float64],
           q_dot: NDArray[np.float64], x_d: float, x_d_dot: float, n: int) -> NDArray[np.float64]:
        z = np.empty(2 * n + 3)
        z[0] = eta
        z[1] = x - x_d
        z[2] = x_dot - x_d_dot
        z[3::2] = q[:n]
        z[4::2] = q_dot[:n]
        return z

    def _reaching(self, c_a_z: float, s: float, force: float, x_d_ddot: float) -> float:
        """The bracket of u without its beta sigma term (the one place it is written).

        ``C (A z + B_f f) - C_3 x_d'' + k sat(s / phi) + alpha s``, with ``c_a_z`` = C A z;
        u = -(this + beta sigma) / (C B). The terms are summed left to right in this order,
        the order ``runs/compiled_laws.py`` repeats term for term.
        """
        return (c_a_z + self._CBf * force - self._C3 * x_d_ddot
                + self._k * saturation(s / self._phi) + self._alpha * s)

    def _validate(self, x: float, x_dot: float, q: ArrayLike, q_dot: ArrayLike, force: float,
                  x_d: float, x_d_dot: float, x_d_ddot: float
                  ) -> tuple[dict[str, float], NDArray[np.float64], NDArray[np.float64]]:
        scalars = {name: _finite_float(value, name) for name, value in (
            ('x', x), ('x_dot', x_dot), ('force', force), ('x_d', x_d), ('x_d_dot', x_d_dot),
            ('x_d_ddot', x_d_ddot))}
        q = _modal_vector(q, 'q', self._n)
        q_dot = _modal_vector(q_dot, 'q_dot', self._n)
        if q.shape != q_dot.shape:
            raise ValueError(f'q and q_dot must have the same shape, found {q.shape} and '
                             f'{q_dot.shape}')
        return scalars, q, q_dot

    def compute(self, x: float, x_dot: float, q: ArrayLike, q_dot: ArrayLike, force: float,
                x_d: float, x_d_dot: float, x_d_ddot: float) -> float:
        """Command of this control step and advance of the controller states.

        Parameters
        ----------
        x, x_dot : float
            Tip position [m] and velocity [m/s].
        q, q_dot : array_like, shape (>= n_design,)
            Modal coordinates and rates; only the first n_design entries are used.
        force : float
            Measured contact force f >= 0 [N].
        x_d, x_d_dot, x_d_ddot : float
            Desired tip position [m], velocity [m/s], acceleration [m/s^2].

        Returns
        -------
        float
            Hub acceleration u [rad/s^2], to be held over the period (with
            ``control.delay_steps = 1``, over the period after this one).
        """
        n = self._n
        if (type(x) in _FAST_SCALARS and type(x_dot) in _FAST_SCALARS
                and type(force) in _FAST_SCALARS and type(x_d) in _FAST_SCALARS
                and type(x_d_dot) in _FAST_SCALARS and type(x_d_ddot) in _FAST_SCALARS
                and type(q) is np.ndarray and type(q_dot) is np.ndarray
                and q.dtype == _FLOAT64 and q_dot.dtype == _FLOAT64 and q.ndim == 1
                and q.shape == q_dot.shape and q.shape[0] >= n
                # Non-finite whenever an input is (inf * 0 and inf - inf are NaN); a finite
                # sum that overflows only sends the call to the full validation.
                and math.isfinite(x + x_dot + force + x_d + x_d_dot + x_d_ddot
                                  + float(np.dot(q, q_dot)))):
            q, q_dot = q.copy(), q_dot.copy()
        else:
            sc, q, q_dot = self._validate(x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot)
            x, x_dot, force = sc['x'], sc['x_dot'], sc['force']
            x_d, x_d_dot, x_d_ddot = sc['x_d'], sc['x_d_dot'], sc['x_d_ddot']
            q, q_dot = q.copy(), q_dot.copy()
        eta, sigma = self._eta, self._sigma
        z = self._z(eta, x, x_dot, q, q_dot, x_d, x_d_dot, n)
        if self._delay:
            x, x_dot, q, q_dot, x_d, x_d_dot = self._predicted(z, q, q_dot, force, x_d,
                                                               x_d_dot, x_d_ddot)
        s, c_a_z, a2_z = (self._rows @ z).tolist()
        u = -(self._reaching(c_a_z, s, force, x_d_ddot) + self._beta * sigma) / self._cb
        if not math.isfinite(u):
            raise ValueError(f'command u = {u!r} is not finite')
        e, e_dot = x - x_d, x_dot - x_d_dot
        e_ddot = (a2_z + self._B2 * u + self._Bf2 * force) - x_d_ddot
        self._last = (s, self._M * e_ddot + self._D * e_dot + self._K * e + force, eta, u, e,
                      x_d, sigma)
        self._last_inputs = (x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot)
        self._eta = eta + self._period * (self._K * e + force)
        self._sigma = sigma + self._period * s
        self._previous_u = u
        return u

    def _predicted(self, z: NDArray[np.float64], q: NDArray[np.float64],
                   q_dot: NDArray[np.float64], force: float, x_d: float, x_d_dot: float,
                   x_d_ddot: float) -> tuple[float, float, NDArray[np.float64],
                                             NDArray[np.float64], float, float]:
        """Replace z's measured part by its prediction one period ahead (delay 1), in place.

        Returns the inputs the law then runs on: the predicted tip (on the extrapolated
        reference), the modal arrays with their first n_design entries predicted (the others,
        which the law does not read, as measured), and the extrapolated reference.
        """
        n = self._n
        z[1:] = self._predictor.predict(  # type: ignore[union-attr]  # delay 1: a predictor
            z[1:], self._previous_u, force, x_d_ddot)
        T = self._period
        x_d = x_d + T * x_d_dot + 0.5 * T * T * x_d_ddot
        x_d_dot = x_d_dot + T * x_d_ddot
        q[:n] = z[3::2]
        q_dot[:n] = z[4::2]
        return x_d + z[1], x_d_dot + z[2], q, q_dot, x_d, x_d_dot

    def compiled_form(self) -> CompiledForm:
        """The gains (:data:`COMPILED_GAINS`), the stacked rows ``[C; C A; A[2]]`` and the
        predictor's matrix (delay 1) of the active design."""
        gains = np.array([self._CBf, self._C3, self._k, self._phi, self._alpha, self._beta,
                          self._cb, self._B2, self._Bf2, self._M, self._D, self._K,
                          self._period])
        predictor = self._predictor.matrix if self._predictor is not None else None
        return CompiledForm(CompiledKind.SLIDING_MODE, gains, np.ascontiguousarray(self._rows),
                            predictor, self._n)

    def running_state(self) -> NDArray[np.float64]:
        """``[eta, sigma, u_{k-1}]``: the integrals [N s], [m] and the command held [rad/s^2]."""
        return np.array([self._eta, self._sigma, self._previous_u])

    def resume(self, state: NDArray[np.float64], last: CompiledInstant) -> None:
        """The law after :meth:`compute` of ``last``, with the states ``state``.

        The inputs :meth:`redesign` matches are rebuilt as :meth:`compute` kept them (with the
        delay, its prediction from the command it then held).
        """
        m, (x_d, x_d_dot, x_d_ddot) = last.measurement, last.desired
        eta, sigma, previous = (float(value) for value in last.before)
        x, x_dot, force = float(m.x), float(m.x_dot), float(m.force)
        q, q_dot = np.array(m.q, dtype=float), np.array(m.q_dot, dtype=float)
        if self._delay:
            self._previous_u = previous
            z = self._z(eta, x, x_dot, q, q_dot, x_d, x_d_dot, self._n)
            x, x_dot, q, q_dot, x_d, x_d_dot = self._predicted(z, q, q_dot, force, x_d,
                                                               x_d_dot, x_d_ddot)
        self._last_inputs = (x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot)
        s, impedance_error, eta_used = last.outputs
        self._last = (s, impedance_error, eta_used, float(last.command), x - x_d, x_d, sigma)
        self._eta, self._sigma, self._previous_u = (float(value) for value in state)

    def state(self) -> dict[str, float]:
        """Values of the last step.

        Returns
        -------
        dict
            ``s`` [m/s], ``impedance_error`` M e'' + C e' + K e + f [N] with e'' from the
            design model and the applied u, ``eta`` (the value used in the step) [N s],
            ``u`` [rad/s^2], ``e`` [m], ``x_d`` [m], ``sigma`` (integral of s used) [m].
        """
        return dict(zip(STATE_KEYS, self._last))

    def last_step(self) -> tuple[float, ...]:
        """The values of :meth:`state` as a tuple in the order of ``STATE_KEYS`` (no dict)."""
        return self._last

    def redesign(self, new_design: SurfaceDesign) -> dict[str, Any]:
        """Switch to a new design between steps, bumplessly.

        With m the measurements of the last step, the old law would compute at the next step
        s_old = C_old z(m, eta) and u_old(m, eta, sigma). The states are re-set so that the new
        law gives the same values from the same measurements:

            eta'   = (s_old - C_new[1:] z_rest(m)) / C_new[0]
            sigma' = -(C_new B_new u_old + C_new (A_new z' + B_f f) - C_3 x_d''
                       + k sat(s_old/phi) + alpha s_old) / beta        (beta > 0)

        Returns
        -------
        dict
            ``eta``, ``sigma`` (new values) and ``bumpless`` (False when there was no previous
            step, or when beta = 0 so the command cannot be matched; s is still continuous).
        """
        if not isinstance(new_design, SurfaceDesign):
            raise TypeError(f'new_design must be a SurfaceDesign, found '
                            f'{type(new_design).__name__}')
        if self._last_inputs is None:
            self._set_design(new_design)
            return {'eta': self._eta, 'sigma': self._sigma, 'bumpless': False}
        inputs = dict(zip(('x', 'x_dot', 'q', 'q_dot', 'force', 'x_d', 'x_d_dot', 'x_d_ddot'),
                          self._last_inputs))
        if inputs['q'].size < new_design.n_design:
            raise ValueError(f'the last measurements have {inputs["q"].size} modes, the new '
                             f'design needs {new_design.n_design}')
        n_old = self._n
        z_old = self._z(self._eta, inputs['x'], inputs['x_dot'], inputs['q'], inputs['q_dot'],
                        inputs['x_d'], inputs['x_d_dot'], n_old)
        s_old = float(self._C @ z_old)
        u_old = -(self._reaching(float(self._CA @ z_old), s_old, inputs['force'],
                                 inputs['x_d_ddot']) + self._beta * self._sigma) / self._cb
        old = copy.copy(self.__dict__)
        try:
            self._set_design(new_design)
            z_new = self._z(0.0, inputs['x'], inputs['x_dot'], inputs['q'], inputs['q_dot'],
                            inputs['x_d'], inputs['x_d_dot'], self._n)
            c_eta = float(self._C[0])
            if abs(c_eta) <= 1e-12 * float(np.linalg.norm(self._C)):
                raise DesignError(f'bumpless transfer impossible: the new surface has no eta '
                                  f'term (C[0] = {c_eta:.3g})')
            eta = (s_old - float(self._C[1:] @ z_new[1:])) / c_eta
            z_new[0] = eta
            bumpless = self._beta > 0.0
            if bumpless:
                rest = self._reaching(float(self._CA @ z_new), s_old, inputs['force'],
                                      inputs['x_d_ddot'])
                sigma = -(self._cb * u_old + rest) / self._beta
            else:
                sigma = self._sigma
        except Exception:
            self.__dict__.update(old)
            raise
        self._eta = eta
        self._sigma = sigma
        return {'eta': eta, 'sigma': sigma, 'bumpless': bumpless}

"""Modal model of the one-link flexible arm (``docs/plant.md``: "The link" to "Hub torque").

The link is an Euler-Bernoulli beam clamped on a rotating hub, with a point mass at the tip.
Its deflection in the rotating frame is expanded on the clamped-mass modes ``phi_i(x)``, which
are normalised with the mass inner product

    integral_0^l rho phi_i phi_j dx + M_t phi_i(l) phi_j(l) = delta_ij.

With the hub angular acceleration ``u = theta''`` as input and ``f >= 0`` the wall force on the
tip (pointing towards -x), each mode obeys

    q_i'' + 2 zeta_i omega_i q_i' + omega_i^2 q_i = -b_i u - phi_i(l) f,

and the tip coordinate is ``x = l theta + sum_i phi_i(l) q_i``.

The state space of these equations is built once, by :meth:`ModalModel.state_space`, in the
*model order* ``z = [theta, q_1, ..., q_n, theta', q_1', ..., q_n']`` (positions, then
velocities). Every other layout is a permutation or an embedding of it:

* the plant steps the model order itself (:mod:`flexlink_plant.plant`);
* the closed-loop analysis uses the *interleaved order*
  ``p = [theta, theta', q_1, q_1', ..., q_n, q_n'] = z[ModalModel.interleaved_order()]``;
* the controller's design model ``[eta, e, e', q_1, q_1', ...]`` embeds the interleaved order
  (``e = x - x_d`` is the tip row ``hx``, ``e'`` the row ``hv``), see
  ``flexlink_impedance_controller.design.surface.design_model_matrices``.

This module does not import rclpy: it is shared by the plant, the controller's design model,
the batch engine and the analysis.
"""

from dataclasses import dataclass
import functools
import math
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq

from flexlink_msgs_py.params import typed_settings, TypedSettings

from flexlink_plant.params import BEAM_TABLE, MAX_MODES

__all__ = ['BeamParameters', 'ModalModel', 'ModalStateSpace', 'frequency_equation',
           'frequency_roots', 'PAPER_BEAM', 'MAX_MODES', 'torque_terms', 'summed_torque',
           'modal_model']

# Gauss-Legendre nodes used for the modal integrals (exact to round-off for these shapes).
_QUADRATURE_NODES = 256


@typed_settings(BEAM_TABLE)
class BeamParameters(TypedSettings):
    """Physical parameters of the flexible link (``docs/plant.md``, "The link").

    Generated from :data:`flexlink_plant.params.BEAM_TABLE` (defaults, units and ranges are
    declared there once); build with ``BeamParameters.from_values(values)`` or
    ``BeamParameters.defaults(tip_mass=0.5)``.

    Parameters
    ----------
    length : float
        Link length l [m].
    youngs_modulus : float
        Young's modulus E [Pa].
    area_moment : float
        Second moment of area I [m^4].
    mass_per_length : float
        Mass per unit length rho [kg/m].
    tip_mass : float
        Tip point mass M_t [kg].
    hub_inertia : float
        Hub (rotor) inertia J [kg m^2].
    damping : float
        Kelvin-Voigt structural damping coefficient delta [s]; the modal damping
        ratio is ``zeta_i = delta omega_i / 2``.
    """

    length: float
    youngs_modulus: float
    area_moment: float
    mass_per_length: float
    tip_mass: float
    hub_inertia: float
    damping: float

    @property
    def flexural_rigidity(self) -> float:
        """EI [N m^2]."""
        return self.youngs_modulus * self.area_moment

    @property
    def mass_ratio(self) -> float:
        """Tip mass over beam mass, mu = M_t / (rho l) [-]."""
        return self.tip_mass / (self.mass_per_length * self.length)

    @property
    def total_inertia(self) -> float:
        """J_tot = J + rho l^3 / 3 + M_t l^2 [kg m^2], the inertia about the hub."""
        length = self.length
        return (self.hub_inertia + self.mass_per_length * length ** 3 / 3.0
                + self.tip_mass * length ** 2)


#: The paper's parameter set.
PAPER_BEAM = BeamParameters.defaults()


def frequency_equation(lam: ArrayLike, mass_ratio: float) -> np.ndarray:
    """Clamped-mass frequency equation, scaled by 1/cosh(lambda) so it stays bounded.

    ``1 + cos(l) cosh(l) + mu l (cos(l) sinh(l) - sin(l) cosh(l)) = 0`` divided by
    ``cosh(l)``.

    Parameters
    ----------
    lam : float or array_like
        Dimensionless frequency lambda = beta l [-].
    mass_ratio : float
        mu = M_t / (rho l) [-].

    Returns
    -------
    float or ndarray
        The scaled residual [-].
    """
    lam = np.asarray(lam, dtype=float)
    return (1.0 / np.cosh(lam) + np.cos(lam)
            + mass_ratio * lam * (np.cos(lam) * np.tanh(lam) - np.sin(lam)))


def frequency_roots(n_modes: int, mass_ratio: float) -> np.ndarray:
    """Return the first ``n_modes`` positive roots of the frequency equation.

    The roots are bracketed by a sign scan of the scaled equation and refined with Brent's
    method. Each interval ``[k pi, (k + 1) pi]`` holds exactly one root for ``k >= 1`` (and
    the first lies in ``(0, pi)``), which the function checks, so no root is missed or
    duplicated.

    Parameters
    ----------
    n_modes : int
        Number of roots, 0 to ``MAX_MODES``.
    mass_ratio : float
        mu = M_t / (rho l) >= 0 [-].

    Returns
    -------
    ndarray, shape (n_modes,)
        lambda_1 < lambda_2 < ... [-].
    """
    n_modes = _check_mode_count(n_modes)
    if n_modes == 0:
        return np.zeros(0)
    upper = (n_modes + 1) * math.pi
    grid = np.linspace(1e-6, upper, int(upper / 1e-3) + 1)
    values = frequency_equation(grid, mass_ratio)
    crossings = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) <= 0)[0]
    found: list[float] = []
    for index in crossings:
        left, right = grid[index], grid[index + 1]
        if values[index] == 0.0:
            root = left
        else:
            root = brentq(frequency_equation, left, right, args=(mass_ratio,),
                          xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
        if not found or root - found[-1] > 1e-9:
            found.append(root)
    roots = np.array(found[:n_modes])
    if roots.size != n_modes:
        raise ArithmeticError(f'found {roots.size} roots of the frequency equation, '
                              f'expected {n_modes}')
    # One root per pi-interval above the first: a missed or duplicated root would break this.
    bins = np.floor(roots / math.pi).astype(int)
    if np.any(np.diff(bins) != 1):
        raise ArithmeticError(f'frequency roots {roots} are not one per pi-interval')
    return roots


@dataclass(frozen=True)
class ModalStateSpace:
    """The linear equations of the link, ``z' = A z + B u + G f``, ``x = hx z``, ``x' = hv z``.

    Built by :meth:`ModalModel.state_space` in the model order
    ``z = [theta, q_1, ..., q_n, theta', q_1', ..., q_n']``; :meth:`permuted` gives any other
    order of the same states.

    Attributes
    ----------
    A : ndarray, shape (2n+2, 2n+2)
        Free dynamics [1/s, 1/s^2].
    B : ndarray, shape (2n+2,)
        Input column of the hub acceleration u [rad/s^2].
    G : ndarray, shape (2n+2,)
        Column of the wall force f on the tip [N] (it acts towards -x).
    hx, hv : ndarray, shape (2n+2,)
        Rows of the tip position x [m] and velocity x' [m/s].
    """

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    hx: np.ndarray
    hv: np.ndarray

    def permuted(self, order: ArrayLike) -> 'ModalStateSpace':
        """The same system on the states ``z[order]`` (an exact reordering).

        Parameters
        ----------
        order : array_like of int, shape (2n+2,)
            A permutation of ``range(2n+2)``: new state i is old state ``order[i]``.
        """
        order = np.asarray(order, dtype=int)
        if sorted(order.tolist()) != list(range(self.B.size)):
            raise ValueError(f'order must be a permutation of range({self.B.size}), found '
                             f'{order.tolist()}')
        return ModalStateSpace(A=self.A[np.ix_(order, order)], B=self.B[order],
                               G=self.G[order], hx=self.hx[order], hv=self.hv[order])


@functools.lru_cache(maxsize=1)
def _gauss_legendre() -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1], computed once (an eigenvalue problem)."""
    return np.polynomial.legendre.leggauss(_QUADRATURE_NODES)


def _check_mode_count(n_modes: object) -> int:
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)):
        raise TypeError(f'number of modes must be an integer, found {n_modes!r}')
    if not 0 <= n_modes <= MAX_MODES:
        raise ValueError(f'number of modes must be in [0, {MAX_MODES}], found {n_modes}')
    return int(n_modes)


class ModalModel:
    """Truncated modal model of the flexible link.

    Parameters
    ----------
    beam : BeamParameters
        Physical parameters.
    n_modes : int
        Number of flexible modes kept, 0 (rigid link) to ``MAX_MODES``.

    Attributes
    ----------
    lam : ndarray, shape (n,)
        Roots lambda_i of the frequency equation [-].
    omega : ndarray, shape (n,)
        Natural frequencies omega_i [rad/s].
    zeta : ndarray, shape (n,)
        Modal damping ratios zeta_i = delta omega_i / 2 [-].
    phi_tip : ndarray, shape (n,)
        Mass-normalised shapes at the tip, phi_i(l) [1/sqrt(kg)].
    b : ndarray, shape (n,)
        Hub couplings b_i = int rho x phi_i dx + M_t l phi_i(l) [m sqrt(kg)].
    k_t : float
        l - sum_i phi_i(l) b_i [m], the tip's response to a hub acceleration.
    a : float
        sum_i phi_i(l)^2 [1/kg], the tip's modal compliance to a tip force.
    """

    def __init__(self, beam: BeamParameters = PAPER_BEAM, n_modes: int = 4) -> None:
        if not isinstance(beam, BeamParameters):
            raise TypeError(f'beam must be a BeamParameters, found {type(beam).__name__}')
        self.beam = beam
        self.n_modes = _check_mode_count(n_modes)
        length = beam.length
        self.lam = frequency_roots(self.n_modes, beam.mass_ratio)
        self.beta = self.lam / length
        self.omega = self.lam ** 2 * math.sqrt(
            beam.flexural_rigidity / (beam.mass_per_length * length ** 4))
        self.zeta = beam.damping * self.omega / 2.0
        # Unnormalised shapes are scaled by A_i so the mass inner product is 1.
        nodes, weights = _gauss_legendre()
        self._quad_x = 0.5 * length * (nodes + 1.0)
        self._quad_w = 0.5 * length * weights
        self.amplitude = np.ones(self.n_modes)
        raw = self.shapes(self._quad_x)
        raw_tip = self.shapes(np.array([length]))[:, 0]
        norm = (beam.mass_per_length * (raw ** 2) @ self._quad_w
                + beam.tip_mass * raw_tip ** 2)
        self.amplitude = 1.0 / np.sqrt(norm)
        self.phi_tip = self.shapes(np.array([length]))[:, 0]
        shapes = self.shapes(self._quad_x)
        self.b = (beam.mass_per_length * (shapes * self._quad_x) @ self._quad_w
                  + beam.tip_mass * length * self.phi_tip)
        self.k_t = length - float(self.phi_tip @ self.b)
        self.a = float(self.phi_tip @ self.phi_tip)
        self._state_space: ModalStateSpace | None = None

    def shapes(self, x: ArrayLike) -> np.ndarray:
        """Mode shapes phi_i(x) at sample points.

        Uses ``cosh(y) - sigma sinh(y) = (sinh(lambda - y) + cosh(y) sin(lambda)
        - sinh(y) cos(lambda)) / (sinh(lambda) + sin(lambda))`` so that high modes do not
        lose their digits to cancellation.

        Parameters
        ----------
        x : array_like, shape (m,)
            Positions along the link, 0 <= x <= l [m].

        Returns
        -------
        ndarray, shape (n_modes, m)
            phi_i(x) [1/sqrt(kg)].
        """
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if x.ndim != 1:
            raise ValueError(f'x must be 1-D, found shape {x.shape}')
        lam = self.lam[:, None]
        y = self.beta[:, None] * x[None, :]
        sigma = (np.cosh(lam) + np.cos(lam)) / (np.sinh(lam) + np.sin(lam))
        # cosh(y) - sigma sinh(y), written without cancellation for large lambda.
        hyperbolic = ((np.sinh(lam - y) + np.cosh(y) * np.sin(lam) - np.sinh(y) * np.cos(lam))
                      / (np.sinh(lam) + np.sin(lam)))
        shapes = hyperbolic - np.cos(y) + sigma * np.sin(y)
        return self.amplitude[:, None] * shapes

    def mass_inner_products(self) -> np.ndarray:
        """Matrix of mass inner products <phi_i, phi_j> (identity for a correct model) [-]."""
        shapes = self.shapes(self._quad_x)
        return (self.beam.mass_per_length * (shapes * self._quad_w) @ shapes.T
                + self.beam.tip_mass * np.outer(self.phi_tip, self.phi_tip))

    def stiffness_inner_products(self) -> np.ndarray:
        """Matrix of int EI phi_i'' phi_j'' dx, equal to diag(omega_i^2) [1/s^2].

        Computed from the analytic second derivative of the shapes.
        """
        x = self._quad_x
        lam = self.lam[:, None]
        y = self.beta[:, None] * x[None, :]
        sigma = (np.cosh(lam) + np.cos(lam)) / (np.sinh(lam) + np.sin(lam))
        hyperbolic = ((np.sinh(lam - y) + np.cosh(y) * np.sin(lam) - np.sinh(y) * np.cos(lam))
                      / (np.sinh(lam) + np.sin(lam)))
        second = (self.amplitude[:, None] * self.beta[:, None] ** 2
                  * (hyperbolic + np.cos(y) - sigma * np.sin(y)))
        return self.beam.flexural_rigidity * (second * self._quad_w) @ second.T

    def deflection(self, q: ArrayLike, x: ArrayLike) -> np.ndarray:
        """Deflection w(x) = sum_i phi_i(x) q_i in the rotating frame [m].

        Parameters
        ----------
        q : array_like, shape (n_modes,)
            Modal coordinates [sqrt(kg) m].
        x : array_like, shape (m,)
            Positions along the link [m].
        """
        q = _as_vector(q, self.n_modes, 'q')
        return q @ self.shapes(x)

    def tip_position(self, theta: float, q: ArrayLike) -> float:
        """Tip coordinate x = l theta + sum_i phi_i(l) q_i [m]."""
        return self.beam.length * theta + float(self.phi_tip @ _as_vector(q, self.n_modes, 'q'))

    def modal_accelerations(self, q: ArrayLike, q_dot: ArrayLike, u: float, force: float
                            ) -> np.ndarray:
        """q_i'' from the modal equations [sqrt(kg) m / s^2]."""
        q = _as_vector(q, self.n_modes, 'q')
        q_dot = _as_vector(q_dot, self.n_modes, 'q_dot')
        return (-self.b * u - self.phi_tip * force - self.omega ** 2 * q
                - 2.0 * self.zeta * self.omega * q_dot)

    def state_space(self) -> ModalStateSpace:
        """The state space of the link in the model order (module docstring).

        ``theta'' = u`` and ``q'' = -b u - phi(l) f - diag(omega^2) q - diag(2 zeta omega) q'``.
        Built on the first call and kept (the model is not changed after construction);
        the arrays returned are copies.
        """
        if self._state_space is None:
            n = self.n_modes
            size = 2 * n + 2
            a = np.zeros((size, size))
            a[:n + 1, n + 1:] = np.eye(n + 1)
            a[n + 2:, 1:n + 1] = -np.diag(self.omega ** 2)
            a[n + 2:, n + 2:] = -np.diag(2.0 * self.zeta * self.omega)
            b = np.zeros(size)
            b[n + 1] = 1.0
            b[n + 2:] = -self.b
            g = np.zeros(size)
            g[n + 2:] = -self.phi_tip
            hx = np.concatenate(([self.beam.length], self.phi_tip, np.zeros(n + 1)))
            hv = np.concatenate((np.zeros(n + 1), [self.beam.length], self.phi_tip))
            self._state_space = ModalStateSpace(A=a, B=b, G=g, hx=hx, hv=hv)
        ss = self._state_space
        return ModalStateSpace(A=ss.A.copy(), B=ss.B.copy(), G=ss.G.copy(), hx=ss.hx.copy(),
                               hv=ss.hv.copy())

    def interleaved_order(self) -> np.ndarray:
        """Indices of ``p = [theta, theta', q_1, q_1', ...]`` in the model order: p = z[order]."""
        n = self.n_modes
        order = [0, n + 1]
        for i in range(n):
            order += [1 + i, n + 2 + i]
        return np.array(order, dtype=int)

    def hub_torque_row(self) -> tuple:
        """The hub torque as a row on ``[z, u, 1]`` (model order) and a coefficient of f.

        ``tau = J_tot u + sum_i b_i q_i'' + l f`` with q'' from the modal equations:
        ``tau = row @ [z, u, 1] + force_gain f`` (``docs/plant.md``, "Hub torque").

        Returns
        -------
        row : ndarray, shape (2n+4,)
            [N m per unit of each entry].
        force_gain : float
            ``l - b . phi(l)`` [m].
        """
        omega2 = self.omega ** 2
        damping = 2.0 * self.zeta * self.omega
        row = np.concatenate(([0.0], -self.b * omega2, [0.0], -self.b * damping,
                              [self.beam.total_inertia - float(self.b @ self.b), 0.0]))
        return row, self.beam.length - float(self.b @ self.phi_tip)

    def hub_torque(self, q: ArrayLike, q_dot: ArrayLike, u: float, force: float) -> float:
        """Hub torque tau = J_tot u + b^T q'' + l f [N m] (``docs/plant.md``, "Hub torque").

        The row of :meth:`hub_torque_row` summed as the plant sums it (:func:`summed_torque`).
        """
        q = _as_vector(q, self.n_modes, 'q')
        q_dot = _as_vector(q_dot, self.n_modes, 'q_dot')
        row, force_gain = self.hub_torque_row()
        w = np.concatenate(([0.0], q, [0.0], q_dot, [float(u), 1.0]))
        return summed_torque(torque_terms(row), w, force_gain, float(force))

    def convergence_checks(self) -> dict:
        """Truncation checks for this number of modes (``docs/plant.md``, "Truncation checks").

        Returns
        -------
        dict
            ``k_t`` [m] (tends to 0), ``sum_phi_tip_sq`` [1/kg] (tends to 1/M_t),
            ``inverse_tip_mass`` [1/kg], ``static_compliance`` [m/N]
            (sum phi_i(l)^2 / omega_i^2) and ``static_compliance_exact`` = l^3 / (3 EI).
        """
        beam = self.beam
        return {
            'k_t': self.k_t,
            'sum_phi_tip_sq': self.a,
            'inverse_tip_mass': (1.0 / beam.tip_mass) if beam.tip_mass > 0 else math.inf,
            'static_compliance': float(np.sum(self.phi_tip ** 2 / self.omega ** 2)),
            'static_compliance_exact': beam.length ** 3 / (3.0 * beam.flexural_rigidity),
        }

    def modal_table(self) -> list:
        """Return the modes as a list of dicts (index, lambda, omega, zeta, phi_tip, b)."""
        return [{'index': i + 1, 'lambda': float(self.lam[i]),
                 'omega_rad_s': float(self.omega[i]),
                 'omega_hz': float(self.omega[i] / (2.0 * math.pi)),
                 'zeta': float(self.zeta[i]), 'phi_tip': float(self.phi_tip[i]),
                 'b': float(self.b[i])} for i in range(self.n_modes)]


def _as_vector(value: ArrayLike, size: int, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (size,):
        raise ValueError(f'{name} must have shape ({size},), found {array.shape}')
    return array


def torque_terms(row: np.ndarray) -> tuple[tuple[int, float], ...]:
    """The nonzero entries of a hub-torque row as ``((index, coefficient), ...)``, in order."""
    return tuple((int(i), float(row[i])) for i in np.flatnonzero(row))


def summed_torque(terms: Sequence[tuple[int, float]], w: Sequence[float] | np.ndarray,
                  force_gain: float, force: float) -> float:
    """``sum(coefficient * w[index]) + force_gain * force`` term by term, in ``terms`` order [N m].

    One fixed order of rounded products and sums: the plant's per-sample torque and its
    column-by-column torque over a whole run (``FlexiblePlant.hub_torques``) give the same
    bits, which a BLAS dot product, free to reorder its sum, would not promise.
    """
    torque = 0.0
    for index, coefficient in terms:
        torque += coefficient * float(w[index])
    return torque + force_gain * force


@functools.lru_cache(maxsize=64)
def modal_model(beam: BeamParameters, n_modes: int) -> ModalModel:
    """The :class:`ModalModel` of ``beam`` with ``n_modes`` modes, built once per process.

    Building one solves the frequency equation and integrates the mode shapes (about 3 ms).
    A sweep or a run's design checks need the same few models again and again: they share
    this one (a model is not changed after it is built).
    """
    return ModalModel(beam, n_modes)

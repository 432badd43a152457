"""The linearised closed loop of the law with the full plant, continuous and sampled (no rclpy).

Sampled-data convention (the control law in :mod:`.sliding_mode` uses exactly the same one): at the
sampling instant ``t_k = k T_c`` the controller reads the measurements, computes ``u_k`` from
them and from its states ``eta_k`` and ``sigma_k`` (the integral of ``s``), and holds ``u_k``
over ``[t_k, t_k + T_c)`` (zero-order hold). The controller states are then advanced with
forward Euler, ``eta_{k+1} = eta_k + T_c (K e_k + f_k)`` and
``sigma_{k+1} = sigma_k + T_c s_k``. With ``control.delay_steps = 1`` the command of instant k
is held over the next period instead, the law runs on the state its one-step predictor
(:mod:`.predictor`) gives, and the loop's state carries the command being held
(:func:`assemble_sampled_loop`).

The plant is the link's one state space (:meth:`flexlink_plant.model.ModalModel.state_space`)
in its interleaved order ``p = [theta, theta', q_1, q_1', ..., q_N, q_N']``; its zero-order-hold
discretisation for a wall depends on the plant and the wall only and is computed once per
:class:`HeldLoop`, which then gives the transition matrix of any design. The stability map
(:mod:`.sweep`) and the tuner (:mod:`.tune`) analyse the loop through the same class.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

from flexlink_plant.model import ModalModel

from flexlink_impedance_controller.design.predictor import one_step_predictor
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.design.surface import design_state_map, SurfaceDesign

__all__ = ['ClosedLoopResult', 'DesignAnalysis', 'interleaved_plant', 'plant_hold', 'HeldLoop',
           'closed_loop_matrices', 'sampled_closed_loop', 'assemble_sampled_loop',
           'realised_impedance', 'analyze_design', 'ImpedanceErrorPeak',
           'impedance_error_peak']


@dataclass(frozen=True)
class ClosedLoopResult:
    """Linearised closed loop with the full plant for one wall stiffness.

    Attributes
    ----------
    contact_stiffness : float
        k_e [N/m], 0 for free motion.
    continuous_eigenvalues : ndarray of complex
        [rad/s].
    continuous_max_real : float
        [1/s].
    sampled_eigenvalues : ndarray of complex
        Eigenvalues of the one-period transition matrix [-].
    sampled_spectral_radius : float
        [-].
    dominant_sampled_eigenvalue : complex
        The sampled eigenvalue of largest modulus [-].
    stable : bool
        ``sampled_spectral_radius < 1`` (the loop that runs is the sampled one).
    """

    contact_stiffness: float
    continuous_eigenvalues: NDArray[np.inexact[Any]]
    continuous_max_real: float
    sampled_eigenvalues: NDArray[np.inexact[Any]]
    sampled_spectral_radius: float
    dominant_sampled_eigenvalue: complex
    stable: bool


@dataclass(frozen=True)
class DesignAnalysis:
    """Analysis of a design against a full plant.

    Attributes
    ----------
    C, CB, requested_poles, sliding_poles
        As in :class:`SurfaceDesign`.
    closed_loop : tuple of ClosedLoopResult
        Free motion first, then each contact stiffness.
    impedance_error_max : float
        max over (0, omega_0] of |G(jw) - G_t(jw)| / |G_t(jw)| [-], with G the realised
        continuous free-motion transfer function f -> e and G_t = -1/(M s^2 + C s + K).
    impedance_error_frequency : float
        Frequency of that maximum [rad/s].
    control_period : float
        [s].
    n_plant, n_design : int
    """

    C: NDArray[np.float64]
    CB: float
    requested_poles: NDArray[np.complex128]
    sliding_poles: NDArray[np.complex128]
    closed_loop: tuple[ClosedLoopResult, ...]
    impedance_error_max: float
    impedance_error_frequency: float
    control_period: float
    n_plant: int
    n_design: int
    settings: ControllerSettings | None = field(repr=False, default=None)

    @property
    def free(self) -> ClosedLoopResult:
        """The free-motion closed loop (k_e = 0)."""
        return self.closed_loop[0]


def interleaved_plant(plant_model: ModalModel) -> tuple[NDArray[np.float64], ...]:
    """The plant's state space in p = [theta, theta', q_1, q_1', ..., q_N, q_N'].

    Returns
    -------
    Ap, Bp, Bfp, Cx, Cv : ndarray
        ``p' = Ap p + Bp u + Bfp f``, ``x = Cx p``, ``x' = Cv p`` (the model's state space
        permuted by :meth:`~flexlink_plant.model.ModalModel.interleaved_order`).
    """
    if not isinstance(plant_model, ModalModel):
        raise TypeError(f'plant_model must be a ModalModel, found '
                        f'{type(plant_model).__name__}')
    ss = plant_model.state_space().permuted(plant_model.interleaved_order())
    return ss.A, ss.B, ss.G, ss.hx, ss.hv


def plant_hold(plant_model: ModalModel, contact_stiffness: float, period: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Zero-order-hold discretisation of the plant against a wall spring at x = 0.

    ``[A_d, B_d] = expm([[A_p + B_fp k_e C_x, B_p], [0, 0]] T)``: exact over a period with u
    held, the wall spring acting continuously inside it.

    Parameters
    ----------
    plant_model : ModalModel
    contact_stiffness : float
        k_e [N/m], 0 in free motion.
    period : float
        T [s].

    Returns
    -------
    Ad : ndarray, shape (2N+2, 2N+2)
    Bd : ndarray, shape (2N+2,)
    """
    k_e = float(contact_stiffness)
    Ap, Bp, Bfp, Cx, _ = interleaved_plant(plant_model)
    size = Ap.shape[0]
    block = np.zeros((size + 1, size + 1))
    block[:size, :size] = Ap + np.outer(Bfp, k_e * Cx)
    block[:size, size] = Bp
    E = expm(block * period)
    return E[:size, :size].copy(), E[:size, size].copy()


class HeldLoop:
    """The sampled loop of one plant and wall, for any design with ``n_design`` modes.

    The plant's zero-order-hold matrices (:func:`plant_hold`) and the map from its state to
    the design state (:func:`.surface.design_state_map`) are computed once.

    Parameters
    ----------
    plant_model : ModalModel
    n_design : int
        Design modes of the designs to analyse (<= ``plant_model.n_modes``).
    contact_stiffness : float
        k_e [N/m], 0 in free motion.
    period : float
        Control period T_c [s], > 0.
    """

    def __init__(self, plant_model: ModalModel, n_design: int, contact_stiffness: float,
                 period: float):
        period = float(period)
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f'period must be a finite number > 0, found {period!r}')
        self.contact_stiffness = float(contact_stiffness)
        self.period = period
        self.Pz, self.ez = design_state_map(n_design, plant_model)
        self.Cx = interleaved_plant(plant_model)[3]
        self.Ad, self.Bd = plant_hold(plant_model, self.contact_stiffness, period)

    def transition_matrix(self, design: SurfaceDesign) -> NDArray[np.float64]:
        """Transition matrix Phi over one period (:func:`assemble_sampled_loop`)."""
        return assemble_sampled_loop(design, self.Ad, self.Bd, self.Cx, self.Pz, self.ez,
                                     self.contact_stiffness, self.period)

    def spectral_radius(self, design: SurfaceDesign) -> float:
        """Largest modulus of the eigenvalues of :meth:`transition_matrix` [-]."""
        return float(np.max(np.abs(np.linalg.eigvals(self.transition_matrix(design)))))


def closed_loop_matrices(design: SurfaceDesign, plant_model: ModalModel,
                         contact_stiffness: float = 0.0) -> dict[str, Any]:
    """Linearised continuous closed loop of the law (sat in its linear region) and plant.

    State w = [p, eta, sigma] with p = [theta, theta', q_1, q_1', ..., q_N, q_N'] the full
    plant state, eta the impedance integral and sigma the integral of s; x_d = 0 and the wall
    at x = 0 (offsets do not change the eigenvalues). The wall force is
    f = k_e x + f_ext, measured and fed forward by the law.

    Returns
    -------
    dict
        ``A`` (w' = A w + B_ext f_ext), ``B_ext``, ``C_e`` (e = C_e w), and the pieces
        ``Ap, Bp, Bfp, Cx, Cv, Pz, ez`` (z = Pz p + ez eta), ``gains``.
    """
    n = design.n_design
    k_e = float(contact_stiffness)
    st = design.settings
    Ap, Bp, Bfp, Cx, Cv = interleaved_plant(plant_model)
    Pz, ez = design_state_map(n, plant_model)
    np_ = Ap.shape[0]
    g = design.linear_gains()
    # u = Gu_p p + gu_eta eta + gu_sigma sigma + gu_f f_ext
    Gu_p = g['G'] @ Pz + g['g_f'] * k_e * Cx
    gu_eta = float(g['G'] @ ez)
    gu_f = g['g_f']
    size = np_ + 2
    A = np.zeros((size, size))
    B_ext = np.zeros(size)
    # plant
    A[:np_, :np_] = Ap + np.outer(Bfp, k_e * Cx) + np.outer(Bp, Gu_p)
    A[:np_, np_] = Bp * gu_eta
    A[:np_, np_ + 1] = Bp * g['g_sigma']
    B_ext[:np_] = Bfp + Bp * gu_f
    # eta' = K e + f
    A[np_, :np_] = (st.impedance_stiffness + k_e) * Cx
    B_ext[np_] = 1.0
    # sigma' = s = C z
    A[np_ + 1, :np_] = design.C @ Pz
    A[np_ + 1, np_] = float(design.C @ ez)
    C_e = np.zeros(size)
    C_e[:np_] = Cx
    return {'A': A, 'B_ext': B_ext, 'C_e': C_e, 'Ap': Ap, 'Bp': Bp, 'Bfp': Bfp, 'Cx': Cx,
            'Cv': Cv, 'Pz': Pz, 'ez': ez, 'gains': g}


def sampled_closed_loop(design: SurfaceDesign, plant_model: ModalModel,
                        contact_stiffness: float = 0.0, period: float | None = None
                        ) -> NDArray[np.float64]:
    """One-period transition matrix of the sampled loop, w_{k+1} = Phi w_k.

    Zero-order hold of u over the period, exact integration of the plant (in contact the
    wall spring acts continuously inside the period), controller states advanced with
    forward Euler: eta_{k+1} = eta_k + T (K e_k + f_k), sigma_{k+1} = sigma_k + T s_k (the
    convention of :class:`flexlink_impedance_controller.control.sliding_mode.SlidingModeLaw`).

    Parameters
    ----------
    period : float, optional
        T [s]; default ``design.settings.control_period``.

    Returns
    -------
    ndarray, shape (2N+4, 2N+4), or (2N+5, 2N+5) with ``control.delay_steps = 1``
        Phi on w = [p, eta, sigma] (and the held command; :func:`assemble_sampled_loop`).
    """
    T = design.settings.control_period if period is None else period
    if not isinstance(design, SurfaceDesign):
        raise TypeError(f'design must be a SurfaceDesign, found {type(design).__name__}')
    return HeldLoop(plant_model, design.n_design, contact_stiffness, T).transition_matrix(design)


def assemble_sampled_loop(design: SurfaceDesign, Ad: NDArray[np.float64],
                          Bd: NDArray[np.float64], Cx: NDArray[np.float64],
                          Pz: NDArray[np.float64], ez: NDArray[np.float64],
                          contact_stiffness: float, period: float) -> NDArray[np.float64]:
    """Transition matrix of the sampled loop from the plant's zero-order-hold matrices.

    With ``design.settings.control_delay_steps = 0``: ``u_k = G z_k + g_f f_k + g_s sigma_k``
    is held over ``[t_k, t_{k+1})``; on w = [p, eta, sigma],

        p_{k+1} = Ad p_k + Bd u_k,  eta_{k+1} = eta_k + T (K e_k + f_k),
        sigma_{k+1} = sigma_k + T C z_k.

    With ``control_delay_steps = 1``: u_{k-1} is held over ``[t_k, t_{k+1})`` and the law runs
    on the predicted measured state ``m^_{k+1} = Phi m_k + g_u u_{k-1} + g_f f_k``
    (:func:`.predictor.one_step_predictor`, x_d = 0); on w = [p, eta, sigma, u_{k-1}],

        z^ = [eta_k, m^_{k+1}],  u_k = G z^ + g_f f_k + g_s sigma_k,
        p_{k+1} = Ad p_k + Bd u_{k-1},  eta_{k+1} = eta_k + T (K e^ + f_k),
        sigma_{k+1} = sigma_k + T C z^,  u_{k-1} <- u_k,

    with f_k = k_e x_k and e^ the first entry of m^ (the law's own arithmetic, in
    :class:`flexlink_impedance_controller.control.sliding_mode.SlidingModeLaw`).

    Parameters
    ----------
    design : SurfaceDesign
    Ad, Bd : ndarray
        Plant (in contact with ``contact_stiffness``) sampled at ``period`` with a
        zero-order hold on u.
    Cx, Pz, ez : ndarray
        Tip-position row, and the maps from the plant state and from eta to z
        (:func:`.surface.design_state_map`).
    contact_stiffness : float
        k_e [N/m], 0 in free motion.
    period : float
        T_c [s].

    Returns
    -------
    ndarray
        Phi on w = [p, eta, sigma] (delay 0) or [p, eta, sigma, u_{k-1}] (delay 1).
    """
    k_e, T = float(contact_stiffness), float(period)
    st = design.settings
    g = design.linear_gains()
    n_p = Ad.shape[0]
    force_row = k_e * Cx  # f = k_e x
    if not st.control_delay_steps:
        Phi = np.zeros((n_p + 2, n_p + 2))
        Phi[:n_p, :n_p] = Ad + np.outer(Bd, g['G'] @ Pz + g['g_f'] * force_row)
        Phi[:n_p, n_p] = Bd * float(g['G'] @ ez)
        Phi[:n_p, n_p + 1] = Bd * g['g_sigma']
        Phi[n_p, :n_p] = T * (st.impedance_stiffness + k_e) * Cx
        Phi[n_p, n_p] = 1.0
        Phi[n_p + 1, :n_p] = T * (design.C @ Pz)
        Phi[n_p + 1, n_p] = T * float(design.C @ ez)
        Phi[n_p + 1, n_p + 1] = 1.0
        return Phi
    predictor = one_step_predictor(design, T)
    # m^ = M_p p + g_u u_prev (the measured design state m = Pz[1:] p; eta does not enter m)
    M_p = predictor.transition @ Pz[1:] + np.outer(predictor.force_gain, force_row)
    g_u = predictor.command_gain
    G, C = g['G'], design.C
    # z^ = ez eta + [0; m^]
    u_p = G[1:] @ M_p + g['g_f'] * force_row
    u_prev = float(G[1:] @ g_u)
    eta, sigma, held = n_p, n_p + 1, n_p + 2
    Phi = np.zeros((n_p + 3, n_p + 3))
    Phi[:n_p, :n_p] = Ad
    Phi[:n_p, held] = Bd
    Phi[eta, :n_p] = T * (st.impedance_stiffness * M_p[0] + force_row)
    Phi[eta, eta] = 1.0
    Phi[eta, held] = T * st.impedance_stiffness * g_u[0]
    Phi[sigma, :n_p] = T * (C[1:] @ M_p)
    Phi[sigma, eta] = T * float(C @ ez)
    Phi[sigma, sigma] = 1.0
    Phi[sigma, held] = T * float(C[1:] @ g_u)
    Phi[held, :n_p] = u_p
    Phi[held, eta] = float(G @ ez)
    Phi[held, sigma] = g['g_sigma']
    Phi[held, held] = u_prev
    return Phi


def realised_impedance(design: SurfaceDesign, plant_model: ModalModel, omegas: ArrayLike
                       ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Realised continuous free-motion transfer function from tip force f to e.

    Parameters
    ----------
    design : SurfaceDesign
    plant_model : ModalModel
        The plant the loop is closed with.
    omegas : array_like, shape (m,)
        Frequencies [rad/s].

    Returns
    -------
    realised, target : ndarray of complex, shape (m,)
        G(jw) and the target -1/(M (jw)^2 + C jw + K) [m/N].
    """
    omegas = np.asarray(omegas, dtype=float).reshape(-1)
    parts = closed_loop_matrices(design, plant_model, 0.0)
    A, B, Ce = parts['A'], parts['B_ext'], parts['C_e']
    # Modal form G = (Ce V) diag(1/(jw - lambda)) (V^-1 B) when V is well conditioned (one
    # eigendecomposition for all frequencies), else one linear solve per frequency.
    values, vectors = np.linalg.eig(A)
    if np.linalg.cond(vectors) < 1e8:
        left = Ce @ vectors
        right = np.linalg.solve(vectors, B.astype(complex))
        realised = (1.0 / (1j * omegas[:, None] - values[None, :])) @ (left * right)
    else:
        eye = np.eye(A.shape[0])
        realised = np.array([Ce @ np.linalg.solve(1j * w * eye - A, B) for w in omegas],
                            dtype=complex)
    st = design.settings
    s = 1j * omegas
    target = -1.0 / (st.impedance_mass * s ** 2 + st.impedance_damping * s
                     + st.impedance_stiffness)
    return realised, target


def _closed_loop_result(design: SurfaceDesign, plant_model: ModalModel, k_e: float
                        ) -> ClosedLoopResult:
    parts = closed_loop_matrices(design, plant_model, k_e)
    cont = np.linalg.eigvals(parts['A'])
    disc = np.linalg.eigvals(sampled_closed_loop(design, plant_model, k_e))
    k = int(np.argmax(np.abs(disc)))
    rho = float(np.abs(disc[k]))
    return ClosedLoopResult(contact_stiffness=float(k_e), continuous_eigenvalues=cont,
                            continuous_max_real=float(np.max(cont.real)),
                            sampled_eigenvalues=disc, sampled_spectral_radius=rho,
                            dominant_sampled_eigenvalue=complex(disc[k]), stable=rho < 1.0)


def analyze_design(design: SurfaceDesign, plant_model: ModalModel,
                   contact_stiffnesses: Sequence[float] = (100.0, 1000.0),
                   n_frequencies: int = 400) -> 'DesignAnalysis':
    """Analyse a design against the full plant (continuous and sampled).

    The controller uses only the first n_design modal measurements; the plant keeps all of
    ``plant_model``'s modes. The sampled loop follows :func:`sampled_closed_loop` (ZOH of u,
    forward-Euler controller states). ``impedance_error_max`` is taken on the continuous
    free-motion loop by :func:`impedance_error_peak` (``n_frequencies`` log-spaced frequencies in
    [1e-3 omega_0, omega_0], refined around the lightly damped poles).

    Returns
    -------
    DesignAnalysis
    """
    if not isinstance(design, SurfaceDesign):
        raise TypeError(f'design must be a SurfaceDesign, found {type(design).__name__}')
    stiffnesses = [float(k) for k in np.atleast_1d(np.asarray(contact_stiffnesses, float))]
    for k in stiffnesses:
        if not (math.isfinite(k) and k >= 0.0):
            raise ValueError(f'contact stiffness must be finite and >= 0, found {k!r}')
    results = [_closed_loop_result(design, plant_model, 0.0)]
    results += [_closed_loop_result(design, plant_model, k) for k in stiffnesses]
    peak = impedance_error_peak(design, plant_model, n_frequencies)
    return DesignAnalysis(C=design.C, CB=design.CB, requested_poles=design.requested_poles,
                          sliding_poles=design.sliding_poles, closed_loop=tuple(results),
                          impedance_error_max=peak.maximum,
                          impedance_error_frequency=peak.frequency,
                          control_period=design.settings.control_period,
                          n_plant=plant_model.n_modes, n_design=design.n_design,
                          settings=design.settings)


@dataclass(frozen=True)
class ImpedanceErrorPeak:
    """Relative impedance error |G - G_t| / |G_t| over (0, omega_0] with its located peak.

    Attributes
    ----------
    maximum : float
        Largest relative error [-], located on a grid refined around the lightly damped
        closed-loop poles and polished by a bounded scalar search.
    frequency : float
        Where it occurs [rad/s].
    median : float
        Median of the error over the uniform log grid [-] (the refined points excluded, so
        that the refinement does not weight the median).
    omegas, errors : ndarray
        Every frequency evaluated [rad/s] (sorted) and the error there [-].
    """

    maximum: float
    frequency: float
    median: float
    omegas: NDArray[np.float64] = field(repr=False)
    errors: NDArray[np.float64] = field(repr=False)


def _relative_impedance_error(design: SurfaceDesign, plant_model: ModalModel,
                              omegas: ArrayLike) -> NDArray[np.float64]:
    realised, target = realised_impedance(design, plant_model, omegas)
    return np.abs(realised - target) / np.abs(target)


def impedance_error_peak(design: SurfaceDesign, plant_model: ModalModel,
                         n_frequencies: int = 400, low_fraction: float = 1e-3,
                         polish: bool = True) -> 'ImpedanceErrorPeak':
    """Locate the largest relative impedance error over (0, omega_0].

    The error of a lightly damped closed loop peaks within a few |Re p| of Im p for each
    pole p; a uniform log grid steps over such a peak (the paper's design: 43.5 on 400 points
    against 47.4 at the peak). The grid is refined with points spaced by fractions of |Re p|
    around every closed-loop pole with 0 < Im p <= omega_0 (and not heavily damped), and the
    best grid maxima are polished with a bounded scalar search.

    Parameters
    ----------
    design : SurfaceDesign
    plant_model : ModalModel
    n_frequencies : int
        Points of the uniform log grid on [low_fraction omega_0, omega_0], >= 2.
    low_fraction : float
        Lower end of the grid relative to omega_0, in (0, 1).
    polish : bool
        Refine the three largest grid maxima with a bounded scalar search (else the
        refined grid's maximum, within about 1 % of the peak).

    Returns
    -------
    ImpedanceErrorPeak
    """
    from scipy.optimize import minimize_scalar

    if not isinstance(design, SurfaceDesign):
        raise TypeError(f'design must be a SurfaceDesign, found {type(design).__name__}')
    n_frequencies = int(n_frequencies)
    if n_frequencies < 2:
        raise ValueError(f'n_frequencies must be >= 2, found {n_frequencies}')
    if not 0.0 < low_fraction < 1.0:
        raise ValueError(f'low_fraction must be in (0, 1), found {low_fraction!r}')
    omega0 = design.settings.as_values()['impedance.bandwidth']
    low = low_fraction * omega0
    grid = np.geomspace(low, omega0, n_frequencies)
    poles = np.linalg.eigvals(closed_loop_matrices(design, plant_model, 0.0)['A'])
    offsets = np.sinh(np.linspace(-4.0, 4.0, 81))  # dense near 0, out to +/- 27 widths
    extra = []
    for p in poles:
        w = abs(p.imag)
        width = abs(p.real)
        if not (0.0 < w and w - 3.0 * width <= omega0 and width < w):
            continue
        extra.append(w + max(width, 1e-9 * w) * offsets)
    omegas = np.concatenate([grid] + extra)
    omegas = np.unique(omegas[(omegas >= low) & (omegas <= omega0)])
    errors = _relative_impedance_error(design, plant_model, omegas)
    median = float(np.median(errors[np.isin(omegas, grid)]))
    # Polish the three largest local maxima of the sampled error.
    interior = np.arange(1, omegas.size - 1)
    local = interior[(errors[1:-1] >= errors[:-2]) & (errors[1:-1] >= errors[2:])]
    candidates = list(local[np.argsort(errors[local])[::-1][:3]]) if polish else []
    best_w, best_e = float(omegas[int(np.argmax(errors))]), float(np.max(errors))
    for i in candidates:
        a, b = omegas[i - 1], omegas[i + 1]
        found = minimize_scalar(
            lambda w: -float(_relative_impedance_error(design, plant_model, [w])[0]),
            bounds=(a, b), method='bounded', options={'xatol': 1e-9 * omegas[i]})
        if -found.fun > best_e:
            best_w, best_e = float(found.x), float(-found.fun)
    return ImpedanceErrorPeak(maximum=best_e, frequency=best_w, median=median,
                              omegas=omegas, errors=errors)

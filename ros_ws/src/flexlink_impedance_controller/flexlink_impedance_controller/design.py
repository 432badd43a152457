"""Sliding-surface design and sampled-data analysis of the impedance controller (no rclpy).

The design follows MODEL.md sections 5 to 7 (the derivation of what MODEL.md leaves open is in
``docs/controller.md``):

* design model with ``n = design.modes`` modes, augmented state
  ``z = [eta, e, e', q_1, q_1', ..., q_n, q_n']`` (order ``2n + 3``), ``eta' = K e + f``,
  ``e = x - x_d``, so that ``z' = A z + B u + B_f f + B_d x_d''``;
* QR of ``B``, ``T = Q^T`` with rows reordered so ``T B = [0; B_2]``, partition ``T A T^T``,
  place the ``2n + 2`` eigenvalues of ``A11 - A12 F`` and set ``C = [F 1] T``, ``s = C z``;
* linearised closed loop of the reaching law with the full plant, continuous and sampled.

Sampled-data convention (the control law in :mod:`.law` uses exactly the same one): at the
sampling instant ``t_k = k T_c`` the controller reads the measurements, computes ``u_k`` from
them and from its states ``eta_k`` and ``sigma_k`` (the integral of ``s``), and holds ``u_k``
over ``[t_k, t_k + T_c)`` (zero-order hold). The controller states are then advanced with
forward Euler, ``eta_{k+1} = eta_k + T_c (K e_k + f_k)`` and
``sigma_{k+1} = sigma_k + T_c s_k``.
"""

from dataclasses import dataclass, field
import math

import numpy as np
from scipy.linalg import expm, hessenberg
from scipy.optimize import linear_sum_assignment

from flexlink_msgs_py.errors import InputError
from flexlink_plant.model import BeamParameters, ModalModel

from .settings import ControllerSettings

__all__ = ['DesignError', 'SurfaceDesign', 'ClosedLoopResult', 'DesignAnalysis',
           'design_model_matrices', 'requested_sliding_poles', 'place_single_input',
           'surface_input_gain',
           'design_surface', 'closed_loop_matrices', 'sampled_closed_loop',
           'realised_impedance', 'ImpedanceErrorPeak', 'impedance_error_peak', 'analyze_design',
           'analysis_to_dict', 'format_analysis', 'check_design', 'tip_zeros', 'contact_mode',
           'impedance_limit', 'limits_to_dict', 'format_limits']

#: Relative size of C B, against |C| |B|, under which the surface is refused.
CB_RELATIVE_TOLERANCE = 1e-9

#: Relative error allowed between requested and obtained sliding eigenvalues.
POLE_RELATIVE_TOLERANCE = 1e-6

#: Relative size of a Hessenberg subdiagonal under which a direction counts as uncontrollable.
CONTROLLABILITY_TOLERANCE = 1e-10


class DesignError(InputError):
    """A controller setting or a sliding-surface design is refused; the message says why."""


@dataclass(frozen=True)
class SurfaceDesign:
    """A sliding surface s = C z designed on the n_design-mode model.

    Attributes
    ----------
    C : ndarray, shape (2n+3,)
        Surface row on z = [eta, e, e', q_1, q_1', ...]; s has the unit of e' [m/s].
    CB : float
        C B [m], the input gain of s' (u in rad/s^2).
    A, B, B_f, B_d : ndarray
        Design-model matrices of ``z' = A z + B u + B_f f + B_d x_d''``.
    requested_poles, sliding_poles : ndarray of complex
        Requested and obtained eigenvalues of A11 - A12 F [rad/s].
    F : ndarray, shape (2n+2,)
        Gain of the reduced system.
    T : ndarray, shape (2n+3, 2n+3)
        Orthogonal transform with T B = [0; CB].
    settings : ControllerSettings
    model : ModalModel
        The design model (n_design modes).
    """

    C: np.ndarray
    CB: float
    A: np.ndarray
    B: np.ndarray
    B_f: np.ndarray
    B_d: np.ndarray
    requested_poles: np.ndarray
    sliding_poles: np.ndarray
    F: np.ndarray
    T: np.ndarray
    settings: ControllerSettings
    model: ModalModel

    @property
    def n_design(self):
        """Number of design modes."""
        return self.model.n_modes

    def linear_gains(self):
        """Gains of the law in its linear region, u = G z + g_f f + g_d x_d'' + g_s sigma.

        Returns
        -------
        dict
            ``G`` (row on z), ``g_f`` [rad/(s^2 N)], ``g_d`` [rad/m], ``g_sigma``
            [rad/(s m)] with sigma the integral of s.
        """
        st = self.settings
        alpha_eff = st.reaching_alpha + st.reaching_k / st.reaching_boundary_layer
        return {
            'G': -(self.C @ self.A + alpha_eff * self.C) / self.CB,
            'g_f': -float(self.C @ self.B_f) / self.CB,
            'g_d': -float(self.C @ self.B_d) / self.CB,
            'g_sigma': -st.reaching_beta / self.CB,
        }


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
    continuous_eigenvalues: np.ndarray
    continuous_max_real: float
    sampled_eigenvalues: np.ndarray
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

    C: np.ndarray
    CB: float
    requested_poles: np.ndarray
    sliding_poles: np.ndarray
    closed_loop: tuple
    impedance_error_max: float
    impedance_error_frequency: float
    control_period: float
    n_plant: int
    n_design: int
    settings: ControllerSettings = field(repr=False, default=None)

    @property
    def free(self):
        """The free-motion closed loop (k_e = 0)."""
        return self.closed_loop[0]


# --------------------------------------------------------------------------------------------
# Design model and pole placement


def design_model_matrices(model, stiffness):
    """Matrices of the design model in z = [eta, e, e', q_1, q_1', ..., q_n, q_n'].

    ``z' = A z + B u + B_f f + B_d x_d''`` with ``eta' = K e + f``, ``e'' = x'' - x_d''`` and
    x'', q'' from MODEL.md section 4.

    Parameters
    ----------
    model : ModalModel
        Design model (n modes).
    stiffness : float
        Target stiffness K [N/m].

    Returns
    -------
    A, B, B_f, B_d : ndarray
        Shapes (2n+3, 2n+3) and (2n+3,) three times.
    """
    if not isinstance(model, ModalModel):
        raise TypeError(f'model must be a ModalModel, found {type(model).__name__}')
    n = model.n_modes
    size = 2 * n + 3
    A = np.zeros((size, size))
    B = np.zeros(size)
    B_f = np.zeros(size)
    B_d = np.zeros(size)
    A[0, 1] = stiffness
    B_f[0] = 1.0
    A[1, 2] = 1.0
    B[2] = model.k_t
    B_f[2] = -model.a
    B_d[2] = -1.0
    for i in range(n):
        qi, vi = 3 + 2 * i, 4 + 2 * i
        w2 = model.omega[i] ** 2
        c = 2.0 * model.zeta[i] * model.omega[i]
        A[2, qi] = -model.phi_tip[i] * w2
        A[2, vi] = -model.phi_tip[i] * c
        A[qi, vi] = 1.0
        A[vi, qi] = -w2
        A[vi, vi] = -c
        B[vi] = -model.b[i]
        B_f[vi] = -model.phi_tip[i]
    return A, B, B_f, B_d


def requested_sliding_poles(model, settings):
    """The 2n+2 eigenvalues to assign (MODEL.md section 6) [rad/s].

    Roots of M s^2 + C s + K (a double root when C^2 = 4 M K), then per design mode either
    ``-alpha_v zeta_i omega_i +/- j omega_i`` or the explicit ``vibration.poles`` pair.
    """
    st = settings
    disc = st.impedance_damping ** 2 - 4.0 * st.impedance_mass * st.impedance_stiffness
    centre = -st.impedance_damping / (2.0 * st.impedance_mass)
    if disc >= 0.0:
        root = math.sqrt(disc) / (2.0 * st.impedance_mass)
        poles = [centre - root, centre + root]
    else:
        root = math.sqrt(-disc) / (2.0 * st.impedance_mass)
        poles = [complex(centre, root), complex(centre, -root)]
    n = model.n_modes
    explicit = st.explicit_vibration_poles
    if explicit:
        if len(explicit) != 2 * n:
            raise DesignError(f'vibration.poles: expected {2 * n} numbers for {n} design '
                              f'modes, found {len(explicit)}')
        for i in range(n):
            re, im = explicit[2 * i], explicit[2 * i + 1]
            poles += [complex(re, abs(im)), complex(re, -abs(im))]
    else:
        for i in range(n):
            re = -st.vibration_alpha * model.zeta[i] * model.omega[i]
            poles += [complex(re, model.omega[i]), complex(re, -model.omega[i])]
    return np.array(poles, dtype=complex)


def _check_pole_set(poles, order):
    poles = np.asarray(poles, dtype=complex).ravel()
    if poles.size != order:
        raise DesignError(f'cannot place {poles.size} poles: the reduced system has order '
                          f'{order}, expected {order} poles')
    if not np.all(np.isfinite(poles)):
        raise DesignError(f'cannot place non-finite poles {poles}')
    scale = max(1.0, float(np.max(np.abs(poles)))) if poles.size else 1.0
    unmatched = list(range(poles.size))
    fixed = []
    while unmatched:
        i = unmatched.pop(0)
        p = poles[i]
        if abs(p.imag) <= 1e-12 * scale:
            fixed.append(complex(p.real, 0.0))
            continue
        partners = [j for j in unmatched if abs(poles[j] - np.conj(p)) <= 1e-10 * scale]
        if not partners:
            raise DesignError(f'cannot place pole {p:.6g}: complex pole without its conjugate '
                              f'{np.conj(p):.6g} in the requested set')
        unmatched.remove(partners[0])
        fixed += [complex(p.real, abs(p.imag)), complex(p.real, -abs(p.imag))]
    return np.array(fixed, dtype=complex)


def _match_error(requested, obtained):
    """Per-pole relative error after an optimal one-to-one matching."""
    if requested.size == 0:
        return np.zeros(0), obtained
    cost = np.abs(requested[:, None] - obtained[None, :])
    rows, cols = linear_sum_assignment(cost)
    ordered = obtained[cols[np.argsort(rows)]]
    error = np.abs(ordered - requested) / np.maximum(np.abs(requested), 1.0)
    return error, ordered


def place_single_input(A, b, poles):
    """Single-input pole placement that accepts repeated poles.

    Finds F with eig(A - b F) = poles. The pair (A, b) is brought to controller-Hessenberg
    form by orthogonal transformations (``V^T b = beta e_1``, ``H = V^T A V`` upper Hessenberg),
    where the controllability matrix is triangular and Ackermann's formula reduces to
    ``F_h = e_r^T p(H) / (beta h_21 h_32 ... h_r,r-1)``; ``e_r^T p(H)`` is built as a row vector
    with one real factor (H - lambda I) or quadratic factor (H^2 - 2 Re(lambda) H + |lambda|^2 I)
    at a time, never forming p's coefficients. Eigenvalues of an uncontrollable part (a zero
    subdiagonal) are kept and must be in the requested set.

    Parameters
    ----------
    A : array_like, shape (m, m)
    b : array_like, shape (m,) or (m, 1)
    poles : array_like of complex, shape (m,)
        Closed under conjugation; repeated values allowed [rad/s].

    Returns
    -------
    F : ndarray, shape (m,)
    obtained : ndarray of complex, shape (m,)
        eig(A - b F), matched in order to ``poles``.

    Raises
    ------
    DesignError
        Wrong count, non-conjugate complex pole, an uncontrollable eigenvalue that is not
        requested, or obtained eigenvalues off by more than ``POLE_RELATIVE_TOLERANCE``.
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f'A must be a square matrix, found shape {A.shape}')
    m = A.shape[0]
    b = np.asarray(b, dtype=float).reshape(-1)
    if b.shape != (m,):
        raise ValueError(f'b must have shape ({m},), found {b.shape}')
    poles = _check_pole_set(poles, m)
    if m == 0:
        return np.zeros(0), np.zeros(0, dtype=complex)
    norm_b = float(np.linalg.norm(b))
    scale = max(float(np.linalg.norm(A, 1)), 1e-300)
    # Orthogonal P with P b = beta e_1, then Hessenberg reduction fixing e_1.
    q_b, r_b = np.linalg.qr(b.reshape(-1, 1), mode='complete')
    beta = float(r_b[0, 0])
    H1 = q_b.T @ A @ q_b
    H, Q = hessenberg(H1, calc_q=True)
    V = q_b @ Q
    # Controllable dimension: first negligible subdiagonal (or b itself negligible).
    if norm_b <= CONTROLLABILITY_TOLERANCE * max(scale, 1.0):
        r = 0
    else:
        r = m
        for j in range(m - 1):
            if abs(H[j + 1, j]) <= CONTROLLABILITY_TOLERANCE * scale:
                r = j + 1
                break
    remaining = list(poles)
    if r < m:
        fixed = np.linalg.eigvals(H[r:, r:])
        pscale = max(1.0, float(np.max(np.abs(poles))))
        for lam in fixed:
            dist = [abs(p - lam) for p in remaining]
            k = int(np.argmin(dist)) if dist else -1
            if k < 0 or dist[k] > 1e-6 * max(pscale, abs(lam)):
                raise DesignError(f'cannot place the requested poles: eigenvalue {lam:.6g} of '
                                  f'the design model is uncontrollable from u (controllable '
                                  f'order {r} of {m}) and is not among the requested poles')
            remaining.pop(k)
    remaining = _check_pole_set(np.array(remaining, dtype=complex), r)
    F_h = np.zeros(m)
    if r > 0:
        Hc = H[:r, :r]
        row = np.zeros(r)
        row[-1] = 1.0
        i = 0
        while i < remaining.size:
            p = remaining[i]
            if p.imag == 0.0:
                row = row @ Hc - p.real * row
                i += 1
            else:
                first = row @ Hc
                row = first @ Hc - 2.0 * p.real * first + abs(p) ** 2 * row
                i += 2
        denominator = beta * float(np.prod(np.diag(Hc, -1)))
        F_h[:r] = row / denominator
    F = F_h @ V.T
    obtained = np.linalg.eigvals(A - np.outer(b, F))
    error, ordered = _match_error(poles, obtained)
    if error.size and float(np.max(error)) > POLE_RELATIVE_TOLERANCE:
        k = int(np.argmax(error))
        raise DesignError(f'pole placement inaccurate: requested {poles[k]:.6g}, obtained '
                          f'{ordered[k]:.6g} (relative error {error[k]:.3g} > '
                          f'{POLE_RELATIVE_TOLERANCE:g}); the pair is nearly uncontrollable')
    return F, ordered


def surface_input_gain(C, B):
    """C B, refused when it is (near) zero.

    Parameters
    ----------
    C, B : array_like, shape (m,)

    Returns
    -------
    float
        C B.

    Raises
    ------
    DesignError
        When |C B| <= CB_RELATIVE_TOLERANCE |C| |B|, naming the value.
    """
    C = np.asarray(C, dtype=float).reshape(-1)
    B = np.asarray(B, dtype=float).reshape(-1)
    if C.shape != B.shape:
        raise ValueError(f'C and B must have the same shape, found {C.shape} and {B.shape}')
    cb = float(C @ B)
    bound = CB_RELATIVE_TOLERANCE * float(np.linalg.norm(C) * np.linalg.norm(B))
    if not abs(cb) > bound:
        raise DesignError(f'C B = {cb:.6g} is (near) zero (|C B| <= {bound:.3g} = '
                          f'{CB_RELATIVE_TOLERANCE:g} |C| |B|): the surface does not see the '
                          f'input, u = -(C B)^-1 [...] is undefined')
    return cb


def design_surface(beam, settings):
    """Design the sliding surface on the n_design-mode model (MODEL.md section 6).

    Parameters
    ----------
    beam : BeamParameters
    settings : ControllerSettings

    Returns
    -------
    SurfaceDesign

    Raises
    ------
    DesignError
        Unplaceable pole set or C B near zero.
    """
    if not isinstance(beam, BeamParameters):
        raise TypeError(f'beam must be a BeamParameters, found {type(beam).__name__}')
    if not isinstance(settings, ControllerSettings):
        raise TypeError(f'settings must be a ControllerSettings, found '
                        f'{type(settings).__name__}')
    model = ModalModel(beam, settings.design_modes)
    A, B, B_f, B_d = design_model_matrices(model, settings.impedance_stiffness)
    size = B.size
    Q, R = np.linalg.qr(B.reshape(-1, 1), mode='complete')
    if R[0, 0] < 0.0:
        Q[:, 0] = -Q[:, 0]
    # T = Q^T with its first row (along B) moved last: T B = [0, ..., 0, |B|].
    T = np.vstack([Q[:, 1:].T, Q[:, :1].T])
    A_bar = T @ A @ T.T
    A11 = A_bar[:size - 1, :size - 1]
    A12 = A_bar[:size - 1, size - 1]
    requested = requested_sliding_poles(model, settings)
    F, obtained = place_single_input(A11, A12, requested)
    C = np.concatenate([F, [1.0]]) @ T
    cb = surface_input_gain(C, B)
    return SurfaceDesign(C=C, CB=cb, A=A, B=B, B_f=B_f, B_d=B_d,
                         requested_poles=requested, sliding_poles=obtained, F=F, T=T,
                         settings=settings, model=model)


# --------------------------------------------------------------------------------------------
# Closed loop with the full plant


def _plant_matrices(plant_model):
    """Full plant in p = [theta, theta', q_1, q_1', ..., q_N, q_N'].

    Returns Ap, Bp (input u), Bfp (tip force f), Cx (x = Cx p), Cv (x' = Cv p).
    """
    N = plant_model.n_modes
    size = 2 * N + 2
    Ap = np.zeros((size, size))
    Bp = np.zeros(size)
    Bfp = np.zeros(size)
    Cx = np.zeros(size)
    Cv = np.zeros(size)
    Ap[0, 1] = 1.0
    Bp[1] = 1.0
    Cx[0] = Cv[1] = plant_model.beam.length
    for i in range(N):
        qi, vi = 2 + 2 * i, 3 + 2 * i
        Ap[qi, vi] = 1.0
        Ap[vi, qi] = -plant_model.omega[i] ** 2
        Ap[vi, vi] = -2.0 * plant_model.zeta[i] * plant_model.omega[i]
        Bp[vi] = -plant_model.b[i]
        Bfp[vi] = -plant_model.phi_tip[i]
        Cx[qi] = plant_model.phi_tip[i]
        Cv[vi] = plant_model.phi_tip[i]
    return Ap, Bp, Bfp, Cx, Cv


def closed_loop_matrices(design, plant_model, contact_stiffness=0.0):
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
    if not isinstance(plant_model, ModalModel):
        raise TypeError(f'plant_model must be a ModalModel, found '
                        f'{type(plant_model).__name__}')
    n = design.n_design
    if plant_model.n_modes < n:
        raise ValueError(f'the plant must have at least design.modes = {n} modes, found '
                         f'{plant_model.n_modes}')
    k_e = float(contact_stiffness)
    st = design.settings
    Ap, Bp, Bfp, Cx, Cv = _plant_matrices(plant_model)
    np_ = Ap.shape[0]
    nz = design.C.size
    Pz = np.zeros((nz, np_))
    Pz[1] = Cx
    Pz[2] = Cv
    for i in range(n):
        Pz[3 + 2 * i, 2 + 2 * i] = 1.0
        Pz[4 + 2 * i, 3 + 2 * i] = 1.0
    ez = np.zeros(nz)
    ez[0] = 1.0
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


def sampled_closed_loop(design, plant_model, contact_stiffness=0.0, period=None):
    """One-period transition matrix of the sampled loop, w_{k+1} = Phi w_k.

    Zero-order hold of u over the period, exact integration of the plant (in contact the
    wall spring acts continuously inside the period), controller states advanced with
    forward Euler: eta_{k+1} = eta_k + T (K e_k + f_k), sigma_{k+1} = sigma_k + T s_k (the
    convention of :class:`flexlink_impedance_controller.law.SlidingModeLaw`).

    Parameters
    ----------
    period : float, optional
        T [s]; default ``design.settings.control_period``.

    Returns
    -------
    ndarray, shape (2N+4, 2N+4)
        Phi on w = [p, eta, sigma].
    """
    T = design.settings.control_period if period is None else float(period)
    if not (math.isfinite(T) and T > 0.0):
        raise ValueError(f'period must be a finite number > 0, found {period!r}')
    k_e = float(contact_stiffness)
    parts = closed_loop_matrices(design, plant_model, k_e)
    Ap, Bp, Bfp, Cx = parts['Ap'], parts['Bp'], parts['Bfp'], parts['Cx']
    Pz, ez = parts['Pz'], parts['ez']
    np_ = Ap.shape[0]
    block = np.zeros((np_ + 1, np_ + 1))
    block[:np_, :np_] = Ap + np.outer(Bfp, k_e * Cx)
    block[:np_, np_] = Bp
    E = expm(block * T)
    return assemble_sampled_loop(design, E[:np_, :np_], E[:np_, np_], Cx, Pz, ez, k_e, T)


def assemble_sampled_loop(design, Ad, Bd, Cx, Pz, ez, contact_stiffness, period):
    """Transition matrix of the sampled loop from the plant's zero-order-hold matrices.

    Parameters
    ----------
    design : SurfaceDesign
    Ad, Bd : ndarray
        Plant (in contact with ``contact_stiffness``) sampled at ``period`` with a
        zero-order hold on u.
    Cx, Pz, ez : ndarray
        Tip-position row, and the maps from the plant state and from eta to z
        (:func:`closed_loop_matrices`).
    contact_stiffness : float
        k_e [N/m], 0 in free motion.
    period : float
        T_c [s].

    Returns
    -------
    ndarray
        Phi on w = [p, eta, sigma] (see :func:`sampled_closed_loop`).
    """
    k_e, T = float(contact_stiffness), float(period)
    g = design.linear_gains()
    n_p = Ad.shape[0]
    Phi = np.zeros((n_p + 2, n_p + 2))
    Phi[:n_p, :n_p] = Ad + np.outer(Bd, g['G'] @ Pz + g['g_f'] * k_e * Cx)
    Phi[:n_p, n_p] = Bd * float(g['G'] @ ez)
    Phi[:n_p, n_p + 1] = Bd * g['g_sigma']
    Phi[n_p, :n_p] = T * (design.settings.impedance_stiffness + k_e) * Cx
    Phi[n_p, n_p] = 1.0
    Phi[n_p + 1, :n_p] = T * (design.C @ Pz)
    Phi[n_p + 1, n_p] = T * float(design.C @ ez)
    Phi[n_p + 1, n_p + 1] = 1.0
    return Phi


def realised_impedance(design: 'SurfaceDesign', plant_model: ModalModel, omegas) -> tuple:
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


def _closed_loop_result(design, plant_model, k_e):
    parts = closed_loop_matrices(design, plant_model, k_e)
    cont = np.linalg.eigvals(parts['A'])
    disc = np.linalg.eigvals(sampled_closed_loop(design, plant_model, k_e))
    k = int(np.argmax(np.abs(disc)))
    rho = float(np.abs(disc[k]))
    return ClosedLoopResult(contact_stiffness=float(k_e), continuous_eigenvalues=cont,
                            continuous_max_real=float(np.max(cont.real)),
                            sampled_eigenvalues=disc, sampled_spectral_radius=rho,
                            dominant_sampled_eigenvalue=complex(disc[k]), stable=rho < 1.0)


def analyze_design(design, plant_model, contact_stiffnesses=(100.0, 1000.0), n_frequencies=400):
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


def _pair(value):
    value = complex(value)
    return [float(value.real), float(value.imag)]


def analysis_to_dict(analysis):
    """JSON-ready dict of an analysis; complex numbers as [re, im]."""
    return {
        'sliding_surface': [float(c) for c in analysis.C],
        'cb': float(analysis.CB),
        'requested_poles': [_pair(p) for p in analysis.requested_poles],
        'sliding_poles': [_pair(p) for p in analysis.sliding_poles],
        'closed_loop': [{
            'contact_stiffness': r.contact_stiffness,
            'continuous_max_real': r.continuous_max_real,
            'sampled_spectral_radius': r.sampled_spectral_radius,
            'dominant_sampled_eigenvalue': _pair(r.dominant_sampled_eigenvalue),
            'stable': bool(r.stable),
        } for r in analysis.closed_loop],
        'impedance_error_max': analysis.impedance_error_max,
        'impedance_error_frequency': analysis.impedance_error_frequency,
        'control_period': analysis.control_period,
        'n_plant': analysis.n_plant,
        'n_design': analysis.n_design,
    }


def _fmt(value):
    value = complex(value)
    if value.imag == 0.0:
        return f'{value.real:.6g}'
    sign = '+' if value.imag >= 0 else '-'
    return f'{value.real:.6g} {sign} {abs(value.imag):.6g}j'


def format_analysis(analysis):
    """Readable text of an analysis."""
    lines = [f"sliding surface on z = [eta, e, e', q_1, q_1', ...] "
             f'(n_design = {analysis.n_design}, n_plant = {analysis.n_plant}):',
             '  C = [' + ', '.join(f'{c:.6g}' for c in analysis.C) + ']',
             f'  C B = {analysis.CB:.6g} m',
             'sliding eigenvalues (requested -> obtained) [rad/s]:']
    for req, got in zip(analysis.requested_poles, analysis.sliding_poles):
        lines.append(f'  {_fmt(req)}  ->  {_fmt(got)}')
    lines.append(f'closed loop with the full plant, control period '
                 f'{analysis.control_period:g} s:')
    for r in analysis.closed_loop:
        label = 'free motion' if r.contact_stiffness == 0.0 else \
            f'contact k_e = {r.contact_stiffness:g} N/m'
        lines.append(f'  {label}: continuous max Re = {r.continuous_max_real:.6g} 1/s, '
                     f'sampled spectral radius = {r.sampled_spectral_radius:.6f} '
                     f'(eigenvalue {_fmt(r.dominant_sampled_eigenvalue)}) -> '
                     + ('stable' if r.stable else 'UNSTABLE'))
    lines.append(f'impedance error max over (0, omega_0]: {analysis.impedance_error_max:.3e} '
                 f'at {analysis.impedance_error_frequency:.4g} rad/s')
    return '\n'.join(lines)


def _radius(value):
    """A spectral radius for a message: 6 decimals near 1, 6 significant digits when huge."""
    return f'{value:.6f}' if abs(value) < 1e6 else f'{value:.6g}'


def check_design(beam, settings, plant_model):
    """Design and validate, as the controller node does before accepting settings.

    Returns
    -------
    design : SurfaceDesign
    analysis : DesignAnalysis
        Checked against ``settings.validation_contact_stiffness``.
    warnings : list of str
        Contact instabilities when ``settings.validation_strict`` is False.

    Raises
    ------
    DesignError
        C B near zero, unplaceable poles, unstable sampled free-motion loop, or (strict)
        an unstable sampled contact loop; the message names the eigenvalue and condition.
    """
    design = design_surface(beam, settings)
    analysis = analyze_design(design, plant_model, settings.validation_contact_stiffness)
    free = analysis.free
    T = settings.control_period
    if not free.stable:
        raise DesignError(f'sampled free-motion closed loop unstable at control.period = '
                          f'{T:g} s: spectral radius {_radius(free.sampled_spectral_radius)} >= 1 '
                          f'(eigenvalue {_fmt(free.dominant_sampled_eigenvalue)}); '
                          f'continuous max Re = {free.continuous_max_real:.6g} 1/s')
    warnings = []
    for r in analysis.closed_loop[1:]:
        if r.stable:
            continue
        message = (f'sampled contact closed loop unstable for k_e = {r.contact_stiffness:g} '
                   f'N/m at control.period = {T:g} s: spectral radius '
                   f'{_radius(r.sampled_spectral_radius)} >= 1 (eigenvalue '
                   f'{_fmt(r.dominant_sampled_eigenvalue)})')
        if settings.validation_strict:
            raise DesignError(message + '; set validation.strict = false to accept')
        warnings.append(message)
    return design, analysis, warnings


# --------------------------------------------------------------------------------------------
# Limits of the achievable impedance: zeros of u -> tip and the contact mode


def tip_zeros(model: ModalModel) -> np.ndarray:
    """Transmission zeros from the hub acceleration u to the tip position x [rad/s].

    Finite generalised eigenvalues of the Rosenbrock pencil of ``x = l theta + sum phi_i q_i``
    with ``theta'' = u`` and the modes of MODEL.md section 4 (tip force zero). Zeros with
    positive real part (non-minimum phase) bound how closely any controller acting through u
    can realise a target tip impedance (``docs/controller.md``, section 7).

    Parameters
    ----------
    model : ModalModel
        The design model (or any modal model).

    Returns
    -------
    ndarray of complex
        Sorted by real part.
    """
    from scipy.linalg import eigvals

    if not isinstance(model, ModalModel):
        raise TypeError(f'model must be a ModalModel, found {type(model).__name__}')
    Ap, Bp, _, Cx, _ = _plant_matrices(model)
    n = Ap.shape[0]
    system = np.zeros((n + 1, n + 1))
    system[:n, :n] = Ap
    system[:n, n] = Bp
    system[n, :n] = Cx
    mass = np.zeros((n + 1, n + 1))
    mass[:n, :n] = np.eye(n)
    values = eigvals(system, mass)
    values = values[np.isfinite(values)]
    return values[np.argsort(values.real)]


def contact_mode(model: ModalModel, contact_stiffness: float) -> dict:
    """The contact mode of the link against a wall, hub acceleration held (u = 0).

    The modal stiffness becomes ``diag(omega_i^2) + k_e phi phi^T`` (mass matrix the
    identity); its eigenvectors v_j are the constrained modes. The contact mode is the one
    storing the largest share ``k_e (phi^T v_j)^2 / omega_j^2`` of its strain energy in the
    wall; its effective tip mass is ``1 / (phi^T v_j)^2``.

    Parameters
    ----------
    model : ModalModel
    contact_stiffness : float
        k_e [N/m], > 0.

    Returns
    -------
    dict
        ``frequency`` [rad/s], ``effective_mass`` [kg], ``wall_energy_fraction`` [-],
        ``tip_mass_free`` = 1 / sum phi_i^2 [kg] (effective tip mass of the modal model for a
        force at the tip, u held), ``contact_stiffness`` [N/m].
    """
    if not isinstance(model, ModalModel):
        raise TypeError(f'model must be a ModalModel, found {type(model).__name__}')
    k_e = float(contact_stiffness)
    if not (math.isfinite(k_e) and k_e > 0.0):
        raise ValueError(f'contact_stiffness must be finite and > 0, found {contact_stiffness!r}')
    if model.n_modes == 0:
        raise ValueError('the model has no flexible modes: no contact mode (found n_modes = 0)')
    phi = np.asarray(model.phi_tip, dtype=float)
    stiffness = np.diag(np.asarray(model.omega, dtype=float) ** 2) + k_e * np.outer(phi, phi)
    squares, vectors = np.linalg.eigh(stiffness)
    participation = (phi @ vectors) ** 2
    share = k_e * participation / squares
    j = int(np.argmax(share))
    return {'contact_stiffness': k_e, 'frequency': float(math.sqrt(squares[j])),
            'effective_mass': float(1.0 / participation[j]),
            'wall_energy_fraction': float(share[j]),
            'tip_mass_free': float(1.0 / np.sum(phi ** 2))}


def impedance_limit(settings: ControllerSettings, plant_model: ModalModel) -> list:
    """Error of the target impedance that no controller acting through u can avoid.

    At a zero z of u -> x with Re z > 0 the realised f -> e transfer of any internally stable
    loop equals the one with u = 0, ``G_0(z) = -sum phi_i^2 / (z^2 + 2 zeta_i omega_i z +
    omega_i^2)``, so the relative error E = G/G_t - 1 is pinned to
    ``E(z) = -(M z^2 + C z + K) G_0(z) - 1`` (derivation in ``docs/controller.md``).

    Parameters
    ----------
    settings : ControllerSettings
        Target M, C, K and omega_0.
    plant_model : ModalModel

    Returns
    -------
    list of dict
        One per non-minimum-phase zero: ``zero`` [rad/s] (complex), ``pinned_error`` |E(z)|
        [-], ``band_weight`` = (2/pi) arctan(omega_0/|z|) (the Poisson weight of (0, omega_0]
        for a real zero) [-].
    """
    if not isinstance(settings, ControllerSettings):
        raise TypeError(f'settings must be a ControllerSettings, found '
                        f'{type(settings).__name__}')
    values = settings.as_values()
    mass, damping, stiffness = (values['impedance.mass'], values['impedance.damping'],
                                values['impedance.stiffness'])
    omega0 = values['impedance.bandwidth']
    phi = np.asarray(plant_model.phi_tip, dtype=float)
    omega = np.asarray(plant_model.omega, dtype=float)
    zeta = np.asarray(plant_model.zeta, dtype=float)
    result = []
    for z in tip_zeros(plant_model):
        if z.real <= 1e-9 * max(abs(z), 1.0) or z.imag < 0.0:
            continue
        g0 = -np.sum(phi ** 2 / (z ** 2 + 2.0 * zeta * omega * z + omega ** 2))
        pinned = -(mass * z ** 2 + damping * z + stiffness) * g0 - 1.0
        result.append({'zero': complex(z), 'pinned_error': float(abs(pinned)),
                       'band_weight': float(2.0 / math.pi * math.atan(omega0 / abs(z)))})
    return result


def limits_to_dict(design: SurfaceDesign, plant_model: ModalModel,
                   contact_stiffnesses=()) -> dict:
    """JSON-ready limits of a design: zeros u -> tip, contact modes, pinned impedance error.

    Parameters
    ----------
    design : SurfaceDesign
    plant_model : ModalModel
        The plant the loop is closed with.
    contact_stiffnesses : sequence of float
        Walls [N/m] (values <= 0 skipped).

    Returns
    -------
    dict
        ``tip_zeros`` of the design model and ``plant_tip_zeros`` ([re, im] [rad/s]),
        ``non_minimum_phase_zeros`` of the design model, ``contact_modes`` (one dict per wall
        of :func:`contact_mode` on the plant), ``impedance_limit`` (:func:`impedance_limit`
        on the plant, zeros as [re, im]).
    """
    design_zeros = tip_zeros(design.model)
    limits = impedance_limit(design.settings, plant_model)
    return {
        'tip_zeros': [_pair(z) for z in design_zeros],
        'non_minimum_phase_zeros': [_pair(z) for z in design_zeros if z.real > 0.0],
        'plant_tip_zeros': [_pair(z) for z in tip_zeros(plant_model)],
        'contact_modes': [contact_mode(plant_model, k) for k in contact_stiffnesses
                          if k > 0.0 and plant_model.n_modes > 0],
        'impedance_limit': [dict(entry, zero=_pair(entry['zero'])) for entry in limits],
    }


def format_limits(limits: dict) -> str:
    """Readable text of :func:`limits_to_dict`."""
    def zeros(pairs):
        return ', '.join(_fmt(complex(*p)) for p in pairs) or 'none'

    lines = ['zeros u -> tip x of the design model [rad/s]: ' + zeros(limits['tip_zeros']),
             '  non-minimum-phase: ' + zeros(limits['non_minimum_phase_zeros']),
             'zeros u -> tip x of the plant [rad/s]: ' + zeros(limits['plant_tip_zeros'])]
    for entry in limits['impedance_limit']:
        lines.append(f'  at z = {_fmt(complex(*entry["zero"]))} any stabilising controller '
                     f'realises |G/G_t - 1| = {entry["pinned_error"]:.4g} (Poisson weight of '
                     f'(0, omega_0]: {entry["band_weight"]:.3f})')
    for mode in limits['contact_modes']:
        lines.append(f'contact mode, k_e = {mode["contact_stiffness"]:g} N/m (u held): '
                     f'{mode["frequency"]:.4g} rad/s, effective tip mass '
                     f'{mode["effective_mass"]:.4g} kg ({mode["wall_energy_fraction"]:.0%} of '
                     f'its strain energy in the wall; 1/sum phi_i^2 = '
                     f'{mode["tip_mass_free"]:.4g} kg)')
    return '\n'.join(lines)


# --------------------------------------------------------------------------------------------
# Peaks of the realised impedance error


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
    omegas: np.ndarray = field(repr=False)
    errors: np.ndarray = field(repr=False)


def _relative_impedance_error(design, plant_model, omegas):
    realised, target = realised_impedance(design, plant_model, omegas)
    return np.abs(realised - target) / np.abs(target)


def impedance_error_peak(design: 'SurfaceDesign', plant_model: ModalModel,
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

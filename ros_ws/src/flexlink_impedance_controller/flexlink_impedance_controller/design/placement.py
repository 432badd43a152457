"""Single-input pole placement that accepts repeated poles (no rclpy).

Generic: nothing here knows the flexible link. The sliding-surface design
(:mod:`.surface`) places the eigenvalues of its reduced system with
:func:`place_single_input`.
"""

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import hessenberg
from scipy.optimize import linear_sum_assignment

from flexlink_impedance_controller.design.errors import DesignError

__all__ = ['place_single_input', 'POLE_RELATIVE_TOLERANCE',
           'CONTROLLABILITY_TOLERANCE']

#: Relative error allowed between requested and obtained sliding eigenvalues.
POLE_RELATIVE_TOLERANCE = 1e-6

#: Relative size of a Hessenberg subdiagonal under which a direction counts as uncontrollable.
CONTROLLABILITY_TOLERANCE = 1e-10


def _check_pole_set(poles: ArrayLike, order: int) -> NDArray[np.complex128]:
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


def _match_error(requested: NDArray[np.complex128], obtained: NDArray[np.complex128]
                 ) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
    """Per-pole relative error after an optimal one-to-one matching."""
    if requested.size == 0:
        return np.zeros(0), obtained
    cost = np.abs(requested[:, None] - obtained[None, :])
    rows, cols = linear_sum_assignment(cost)
    ordered = obtained[cols[np.argsort(rows)]]
    error = np.abs(ordered - requested) / np.maximum(np.abs(requested), 1.0)
    return error, ordered


def place_single_input(A: ArrayLike, b: ArrayLike, poles: ArrayLike
                       ) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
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
    remaining: Any = list(poles)  # the list, then the checked array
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

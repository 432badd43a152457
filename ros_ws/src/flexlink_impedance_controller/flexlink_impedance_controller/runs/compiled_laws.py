"""The built-in control laws' commands, compiled: each law's own arithmetic, term for term.

One function per :class:`~flexlink_impedance_controller.control.law_interface.CompiledKind`,
called by the compiled engine's loop (:mod:`.compiled_engine`) at every control instant. Each
reads the numbers of the law's
:meth:`~flexlink_impedance_controller.control.law_interface.ControlLaw.compiled_form` (its
gains in the slots of the law module's ``COMPILED_GAINS``, its matrix, its predictor) and its
running states (:meth:`~.law_interface.ControlLaw.running_state`, advanced in place), and
repeats the law's ``command`` expression by expression in the same order: numba keeps IEEE
semantics (no fast-math, no fused multiply-adds), and the products are ``np.dot``, which
calls the BLAS that NumPy's ``@`` calls (:mod:`.blas_check` checks it), so the results are
the law's bit for bit. A non-finite command leaves the states as they were (the law's own
``command`` does not advance them then) and the engine hands the instant back to the
reference objects.

``outputs`` receives ``(s, impedance_error, eta)`` of the instant (``LAW_STATE_KEYS``, NaN
where the law has none), as the law's ``state`` gives them.
"""

import math

from numba import njit
import numpy as np

__all__ = ['sliding_mode_command', 'collocated_command', 'lqr_command']

# Slots of the sliding-mode law's gains (control/sliding_mode.py COMPILED_GAINS).
(_CBF, _C3, _KGAIN, _PHI, _ALPHA, _BETA, _CB, _B2, _BF2, _M, _D, _K, _PERIOD) = range(13)


@njit(cache=True)
def sliding_mode_command(state, gains, rows, predict, delay, n_design, n, w, x, x_dot, force,
                         x_d, x_d_dot, x_d_ddot, z, predictor_in, predicted, product, outputs):
    """``SlidingModeLaw.compute``; ``state`` = [eta, sigma, u_{k-1}]. Returns u."""
    eta, sigma = state[0], state[1]
    z[0] = eta
    z[1] = x - x_d
    z[2] = x_dot - x_d_dot
    for i in range(n_design):
        z[3 + 2 * i] = w[1 + i]
        z[4 + 2 * i] = w[n + 2 + i]
    x_law, x_dot_law = x, x_dot
    if delay:
        # SlidingModeLaw._predicted: m one period ahead, the reference extrapolated.
        m_size = 2 * n_design + 2
        for i in range(m_size):
            predictor_in[i] = z[1 + i]
        predictor_in[m_size] = state[2]
        predictor_in[m_size + 1] = force
        predictor_in[m_size + 2] = x_d_ddot
        np.dot(predict, predictor_in, predicted)
        for i in range(m_size):
            z[1 + i] = predicted[i]
        period = gains[_PERIOD]
        x_d = x_d + period * x_d_dot + 0.5 * period * period * x_d_ddot
        x_d_dot = x_d_dot + period * x_d_ddot
        x_law, x_dot_law = x_d + z[1], x_d_dot + z[2]
    np.dot(rows, z, product)
    s, c_a_z, a2_z = product[0], product[1], product[2]
    # SlidingModeLaw._reaching, then the beta sigma term and the division by C B.
    v = s / gains[_PHI]
    low = v if v < 1.0 else 1.0
    sat = low if low > -1.0 else -1.0
    u = -(c_a_z + gains[_CBF] * force - gains[_C3] * x_d_ddot + gains[_KGAIN] * sat
          + gains[_ALPHA] * s + gains[_BETA] * sigma) / gains[_CB]
    if not math.isfinite(u):
        return u
    e, e_dot = x_law - x_d, x_dot_law - x_d_dot
    e_ddot = (a2_z + gains[_B2] * u + gains[_BF2] * force) - x_d_ddot
    outputs[0] = s
    outputs[1] = gains[_M] * e_ddot + gains[_D] * e_dot + gains[_K] * e + force
    outputs[2] = eta
    state[0] = eta + gains[_PERIOD] * (gains[_K] * e + force)
    state[1] = sigma + gains[_PERIOD] * s
    state[2] = u
    return u


@njit(cache=True)
def collocated_command(state, gains, theta, theta_dot, x, x_dot, force, x_d, x_d_dot,
                       x_d_ddot, outputs):
    """``CollocatedImpedanceLaw.command``; ``state`` = [x_r, x_r']. Returns u."""
    mass, damping, stiffness = gains[0], gains[1], gains[2]
    k_p, k_d, length, period = gains[3], gains[4], gains[5], gains[6]
    x_r, x_r_dot = state[0], state[1]
    e_r, e_r_dot = x_r - x_d, x_r_dot - x_d_dot
    x_r_ddot = x_d_ddot - (damping * e_r_dot + stiffness * e_r + force) / mass
    u = (x_r_ddot / length + k_d * (x_r_dot / length - theta_dot)
         + k_p * (x_r / length - theta))
    if not math.isfinite(u):
        return u
    state[0] = x_r + period * x_r_dot
    state[1] = x_r_dot + period * x_r_ddot
    e, e_dot = x - x_d, x_dot - x_d_dot
    outputs[0] = math.nan
    outputs[1] = mass * (x_r_ddot - x_d_ddot) + damping * e_dot + stiffness * e + force
    outputs[2] = math.nan
    return u


@njit(cache=True)
def lqr_command(state, gains, rows, n, w, x, x_dot, force, x_d, x_d_dot, x_d_ddot, error,
                outputs):
    """``LqrImpedanceLaw.command``; ``state`` = [eta], ``rows[0]`` = K_p. Returns u."""
    mass, damping, stiffness = gains[0], gains[1], gains[2]
    length, period, k_eta = gains[3], gains[4], gains[5]
    # LqrImpedanceDesign.command_without_eta: the error on the rigid reference, interleaved.
    error[0] = w[0] - x_d / length
    error[1] = w[n + 1] - x_d_dot / length
    for i in range(n):
        error[2 + 2 * i] = w[1 + i]
        error[3 + 2 * i] = w[n + 2 + i]
    eta = state[0]
    u = (x_d_ddot / length - np.dot(rows[0], error)) - k_eta * eta
    if not math.isfinite(u):
        return u
    e = x - x_d
    e_dot = x_dot - x_d_dot
    epsilon = mass * e_dot + damping * e + eta
    outputs[0] = epsilon / mass
    outputs[1] = math.nan
    outputs[2] = eta
    state[0] = eta + period * (stiffness * e + force)
    return u

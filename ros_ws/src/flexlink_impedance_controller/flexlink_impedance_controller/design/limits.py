"""Limits of the achievable impedance: zeros from u to the tip and the contact mode (no rclpy).

Zeros with positive real part (non-minimum phase) of the transfer from the hub acceleration to
the tip bound how closely any controller acting through u can realise a target tip impedance;
derivation in ``docs/controller.md``, section 7.
"""

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import eigvals

from flexlink_plant.model import ModalModel

from flexlink_impedance_controller.design.closed_loop import interleaved_plant
from flexlink_impedance_controller.design.settings import ControllerSettings

__all__ = ['tip_zeros', 'contact_mode', 'impedance_limit']


def tip_zeros(model: ModalModel) -> NDArray[np.complex128]:
    """Transmission zeros from the hub acceleration u to the tip position x [rad/s].

    Finite generalised eigenvalues of the Rosenbrock pencil of ``x = l theta + sum phi_i q_i``
    with ``theta'' = u`` and the modal equations (``docs/plant.md``, "The link"; tip force
    zero). Zeros with positive real part (non-minimum phase) bound how closely any controller
    acting through u can realise a target tip impedance (``docs/controller.md``, section 7).

    Parameters
    ----------
    model : ModalModel
        The design model (or any modal model).

    Returns
    -------
    ndarray of complex
        Sorted by real part.
    """
    if not isinstance(model, ModalModel):
        raise TypeError(f'model must be a ModalModel, found {type(model).__name__}')
    Ap, Bp, _, Cx, _ = interleaved_plant(model)
    n = Ap.shape[0]
    system = np.zeros((n + 1, n + 1))
    system[:n, :n] = Ap
    system[:n, n] = Bp
    system[n, :n] = Cx
    mass = np.zeros((n + 1, n + 1))
    mass[:n, :n] = np.eye(n)
    values: NDArray[np.complex128] = eigvals(system, mass)
    values = values[np.isfinite(values)]
    return values[np.argsort(values.real)]


def contact_mode(model: ModalModel, contact_stiffness: float) -> dict[str, Any]:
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


def impedance_limit(settings: ControllerSettings, plant_model: ModalModel
                    ) -> list[dict[str, Any]]:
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

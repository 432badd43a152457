"""Sliding-surface design on the design model (``docs/controller.md``, sections 1-3; no rclpy).

The design model has ``n = design.modes`` modes and the augmented state
``z = [eta, e, e', q_1, q_1', ..., q_n, q_n']`` (order ``2n + 3``), ``eta' = K e + f``,
``e = x - x_d``, so that ``z' = A z + B u + B_f f + B_d x_d''``. It is an embedding of the link's
one state space (:meth:`flexlink_plant.model.ModalModel.state_space`, taken in its interleaved
order ``[theta, theta', q_1, q_1', ...]``): ``e`` and ``e'`` are its tip rows, the modal rows are
its own, and ``eta`` is added (:func:`design_model_matrices`, :func:`design_state_map`).

QR of ``B`` gives ``T = Q^T`` with rows reordered so ``T B = [0; B_2]``
(:func:`surface_transform`); the partition of ``T A T^T`` gives the reduced system, whose
``2n + 2`` eigenvalues (:func:`requested_sliding_poles`) are placed with
:func:`.placement.place_single_input`; then ``C = [F 1] T`` and ``s = C z``
(:func:`surface_on`). Derivation: ``docs/controller.md``.
"""

from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexlink_plant.model import BeamParameters, modal_model, ModalModel

from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.placement import place_single_input
from flexlink_impedance_controller.design.settings import ControllerSettings

__all__ = ['SurfaceDesign', 'CB_RELATIVE_TOLERANCE', 'design_model_matrices', 'design_state_map',
           'impedance_roots', 'requested_sliding_poles', 'surface_input_gain',
           'surface_transform', 'surface_on', 'design_surface']

#: Relative size of C B, against |C| |B|, under which the surface is refused.
CB_RELATIVE_TOLERANCE = 1e-9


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

    C: NDArray[np.float64]
    CB: float
    A: NDArray[np.float64]
    B: NDArray[np.float64]
    B_f: NDArray[np.float64]
    B_d: NDArray[np.float64]
    requested_poles: NDArray[np.complex128]
    sliding_poles: NDArray[np.complex128]
    F: NDArray[np.float64]
    T: NDArray[np.float64]
    settings: ControllerSettings
    model: ModalModel

    @property
    def n_design(self) -> int:
        """Number of design modes."""
        return self.model.n_modes

    def linear_gains(self) -> dict[str, Any]:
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


def design_model_matrices(model: ModalModel, stiffness: float) -> tuple[NDArray[np.float64], ...]:
    """Matrices of the design model in z = [eta, e, e', q_1, q_1', ..., q_n, q_n'].

    ``z' = A z + B u + B_f f + B_d x_d''`` with ``eta' = K e + f``, ``e'' = x'' - x_d''`` and
    x'', q'' from the model's state space (``docs/plant.md``, "State space"): the modal rows are
    those of :meth:`~flexlink_plant.model.ModalModel.state_space` in the interleaved order, the
    ``e'`` row is the tip-velocity row applied to it, with the input gain ``k_t`` and the force
    gain ``-a`` of the model.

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
    ss = model.state_space().permuted(model.interleaved_order())
    size = ss.B.size + 1
    A = np.zeros((size, size))
    B = np.zeros(size)
    B_f = np.zeros(size)
    B_d = np.zeros(size)
    # eta' = K e + f
    A[0, 1] = stiffness
    B_f[0] = 1.0
    # e' = x' - x_d' and e'' = x'' - x_d'' = hv (A p + B u + G f) - x_d''
    A[1, 2] = 1.0
    A[2, 3:] = (ss.hv @ ss.A)[2:]
    B[2] = model.k_t
    B_f[2] = -model.a
    B_d[2] = -1.0
    # the modes, as in the model
    A[3:, 3:] = ss.A[2:, 2:]
    B[3:] = ss.B[2:]
    B_f[3:] = ss.G[2:]
    return A, B, B_f, B_d


def design_state_map(n_design: int, plant_model: ModalModel) -> tuple[NDArray[np.float64], ...]:
    """The design state z of a plant state p (interleaved order), ``z = Pz p + ez eta``.

    The controller measures the tip (``e = x``, ``e' = x'`` with x_d = 0) and the first
    ``n_design`` modes of the plant.

    Parameters
    ----------
    n_design : int
        Design modes, at most ``plant_model.n_modes``.
    plant_model : ModalModel

    Returns
    -------
    Pz : ndarray, shape (2 n_design + 3, 2 N + 2)
    ez : ndarray, shape (2 n_design + 3,)
    """
    if not isinstance(plant_model, ModalModel):
        raise TypeError(f'plant_model must be a ModalModel, found '
                        f'{type(plant_model).__name__}')
    if plant_model.n_modes < n_design:
        raise ValueError(f'the plant must have at least design.modes = {n_design} modes, found '
                         f'{plant_model.n_modes}')
    ss = plant_model.state_space().permuted(plant_model.interleaved_order())
    nz = 2 * n_design + 3
    Pz = np.zeros((nz, ss.B.size))
    Pz[1] = ss.hx
    Pz[2] = ss.hv
    Pz[3:, 2:2 * n_design + 2] = np.eye(2 * n_design)
    ez = np.zeros(nz)
    ez[0] = 1.0
    return Pz, ez


def impedance_roots(mass: float, damping: float, stiffness: float) -> list[complex]:
    """Roots of the target impedance M s^2 + C s + K [rad/s].

    Real roots in increasing order (a double root when C^2 = 4 M K), else the complex pair
    with the positive imaginary part first.

    Parameters
    ----------
    mass, damping, stiffness : float
        M [kg] (> 0), C [N s/m], K [N/m].

    Returns
    -------
    list of float or complex, length 2
    """
    if not (math.isfinite(mass) and mass > 0.0):
        raise ValueError(f'mass must be finite and > 0, found {mass!r}')
    disc = damping ** 2 - 4.0 * mass * stiffness
    centre = -damping / (2.0 * mass)
    if disc >= 0.0:
        root = math.sqrt(disc) / (2.0 * mass)
        return [centre - root, centre + root]
    root = math.sqrt(-disc) / (2.0 * mass)
    return [complex(centre, root), complex(centre, -root)]


def requested_sliding_poles(model: ModalModel, settings: ControllerSettings
                            ) -> NDArray[np.complex128]:
    """The 2n+2 eigenvalues to assign (``docs/controller.md``, section 2) [rad/s].

    :func:`impedance_roots` of M s^2 + C s + K, then per design mode either
    ``-alpha_v zeta_i omega_i +/- j omega_i`` or the explicit ``vibration.poles`` pair.
    """
    st = settings
    poles = impedance_roots(st.impedance_mass, st.impedance_damping, st.impedance_stiffness)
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


def surface_input_gain(C: ArrayLike, B: ArrayLike) -> float:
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


def surface_transform(B: NDArray[np.float64]) -> NDArray[np.float64]:
    """The orthogonal transform T of the design: ``T B = [0, ..., 0, |B|]``.

    ``T = Q^T`` of the QR of B, its first row (along B, sign fixed so that the last entry of
    T B is positive) moved last. It depends on B only, so on the beam and ``design.modes``,
    not on the target impedance.

    Parameters
    ----------
    B : array_like, shape (m,)

    Returns
    -------
    ndarray, shape (m, m)
    """
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    Q, R = np.linalg.qr(B, mode='complete')
    if R[0, 0] < 0.0:
        Q[:, 0] = -Q[:, 0]
    return np.vstack([Q[:, 1:].T, Q[:, :1].T])


def surface_on(model: ModalModel, settings: ControllerSettings,
               T: NDArray[np.float64] | None = None) -> 'SurfaceDesign':
    """The sliding surface for ``settings`` on the design model ``model``.

    Parameters
    ----------
    model : ModalModel
        The design model (``settings.design_modes`` modes).
    settings : ControllerSettings
    T : ndarray, optional
        :func:`surface_transform` of this model's B, when the caller keeps it across many
        designs (it does not depend on the settings); computed when omitted.

    Returns
    -------
    SurfaceDesign

    Raises
    ------
    DesignError
        Unplaceable pole set or C B near zero.
    """
    A, B, B_f, B_d = design_model_matrices(model, settings.impedance_stiffness)
    T = surface_transform(B) if T is None else T
    size = B.size
    A_bar = T @ A @ T.T
    requested = requested_sliding_poles(model, settings)
    F, obtained = place_single_input(A_bar[:size - 1, :size - 1], A_bar[:size - 1, size - 1],
                                     requested)
    C = np.concatenate([F, [1.0]]) @ T
    cb = surface_input_gain(C, B)
    return SurfaceDesign(C=C, CB=cb, A=A, B=B, B_f=B_f, B_d=B_d,
                         requested_poles=requested, sliding_poles=obtained, F=F, T=T,
                         settings=settings, model=model)


def design_surface(beam: BeamParameters, settings: ControllerSettings) -> 'SurfaceDesign':
    """Design the sliding surface on the n_design-mode model.

    The derivation is in ``docs/controller.md``, sections 1 to 3.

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
    return surface_on(modal_model(beam, settings.design_modes), settings)

"""One-step predictor of the design model, for a command applied one period late (no rclpy).

With ``control.delay_steps = 1`` the command computed from the measurements of instant k is
applied over ``[t_{k+1}, t_{k+2})``, while the command of instant k - 1 is held over
``[t_k, t_{k+1})``. The law then runs on the state it predicts for ``t_{k+1}``: the design
model's measured part ``m = [e, e', q_1, q_1', ..., q_n, q_n']`` (the design state ``z``
without ``eta``, whose row no other row reads), advanced exactly over one period with the
held command, the measured force and the reference acceleration held too:

    m_{k+1} = Phi m_k + g_u u_{k-1} + g_f f_k + g_d x_d''_k
    [Phi, g_u, g_f, g_d] = the first rows of expm([[A_m, B_m, B_fm, B_dm], [0, 0, 0, 0]] T)

The derivation and when to use a delay are in ``docs/controller.md`` (section "A command
applied one period late"). The law (:mod:`.sliding_mode`) and the sampled-loop analysis
(:mod:`.closed_loop`) take their matrices from :func:`one_step_predictor`, so the analysed
loop is the loop that runs.
"""

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from flexlink_impedance_controller.design.surface import SurfaceDesign

__all__ = ['OneStepPredictor', 'one_step_predictor']


@dataclass(frozen=True)
class OneStepPredictor:
    """``m_{k+1} = matrix @ [m_k, u_{k-1}, f_k, x_d''_k]`` over one control period.

    Attributes
    ----------
    matrix : ndarray, shape (2n+2, 2n+5)
        ``[Phi, g_u, g_f, g_d]``: Phi on m = [e, e', q_1, q_1', ...] [-], g_u [m s^2/rad
        and the modal units], g_f [m/N ...], g_d [s^2 ...].
    period : float
        The control period T_c it advances over [s].
    """

    matrix: NDArray[np.float64]
    period: float

    @property
    def transition(self) -> NDArray[np.float64]:
        """Phi, the one-period transition of m with no input [-]."""
        return self.matrix[:, :-3]

    @property
    def command_gain(self) -> NDArray[np.float64]:
        """g_u, the effect of the held command over the period."""
        return self.matrix[:, -3]

    @property
    def force_gain(self) -> NDArray[np.float64]:
        """g_f, the effect of the held contact force over the period."""
        return self.matrix[:, -2]

    def predict(self, m: NDArray[np.float64], command: float, force: float,
                desired_acceleration: float) -> NDArray[np.float64]:
        """The measured design state one period ahead.

        Parameters
        ----------
        m : ndarray, shape (2n+2,)
            [e, e', q_1, q_1', ...] now [m, m/s, modal units].
        command : float
            The command held over the coming period [rad/s^2].
        force : float
            Contact force, held [N].
        desired_acceleration : float
            x_d'', held [m/s^2].

        Returns
        -------
        ndarray, shape (2n+2,)
        """
        v = np.empty(self.matrix.shape[1])
        v[:-3] = m
        v[-3], v[-2], v[-1] = command, force, desired_acceleration
        return self.matrix @ v


def one_step_predictor(design: SurfaceDesign, period: float | None = None) -> OneStepPredictor:
    """The predictor of ``design``'s model over one control period (zero-order holds).

    Parameters
    ----------
    design : SurfaceDesign
    period : float, optional
        T [s], > 0; default ``design.settings.control_period``.

    Returns
    -------
    OneStepPredictor
    """
    if not isinstance(design, SurfaceDesign):
        raise TypeError(f'design must be a SurfaceDesign, found {type(design).__name__}')
    T = design.settings.control_period if period is None else float(period)
    if not (math.isfinite(T) and T > 0.0):
        raise ValueError(f'period must be a finite number > 0 [s], found {period!r}')
    A = np.asarray(design.A, dtype=float)
    size = A.shape[0] - 1  # m leaves out eta, which no other row reads
    if np.any(A[1:, 0] != 0.0):
        raise ValueError('the design model reads eta outside its own row: no predictor of m')
    block = np.zeros((size + 3, size + 3))
    block[:size, :size] = A[1:, 1:]
    block[:size, size] = design.B[1:]
    block[:size, size + 1] = design.B_f[1:]
    block[:size, size + 2] = design.B_d[1:]
    return OneStepPredictor(expm(block * T)[:size].copy(), T)

"""The real plant and the real law stepped in time, for the tests of the sampled-loop analysis.

The analysis (:mod:`flexlink_impedance_controller.design.closed_loop`) predicts how a small
deviation
of the loop evolves in one regime, with the law in the linear region of its saturation. These
helpers run :class:`~flexlink_plant.plant.FlexiblePlant` (exact stepping, unilateral wall) and
:class:`~flexlink_impedance_controller.control.sliding_mode.SlidingModeLaw` at the control period,
twice from
states a small deviation apart, and check that both runs stayed in that regime and region, so
the growth of their difference is what the analysis speaks about.
"""

import numpy as np

from flexlink_impedance_controller.control.sliding_mode import SlidingModeLaw
from flexlink_plant.plant import FlexiblePlant
from flexlink_plant.contact import WallParameters


def wall_plant(model, period, k_e, x_wall=0.0):
    """The plant stepped at the control period against a spring wall (none when k_e = 0)."""
    wall = WallParameters.defaults(position=x_wall, stiffness=max(k_e, 0.0), damping=0.0,
                                   enabled=k_e > 0.0)
    return FlexiblePlant(model, wall, step=period)


def equilibrium(design, model, k_e, penetration=0.01):
    """A rest point of the loop in contact with the wall at x = 0 (the origin when k_e = 0).

    The tip at ``penetration`` pressed with f = k_e penetration, each mode at its static
    deflection ``q_i = -phi_i(l) f / omega_i^2`` (u = 0), x_d where the impedance target is at
    rest (``K e = -f``), and the law's eta and integral of s where s = 0 and u = 0.

    Returns
    -------
    law : SlidingModeLaw
        At the rest point (its two states set as :meth:`SlidingModeLaw.redesign` sets them).
    tip : float
    q : ndarray
    x_d : float
    """
    law = SlidingModeLaw(design)
    tip = penetration if k_e > 0.0 else 0.0
    force = k_e * tip
    q = -model.phi_tip * force / model.omega ** 2
    K = design.settings.impedance_stiffness
    x_d = tip + force / K
    n = design.n_design
    z = np.zeros(2 * n + 3)
    z[1] = tip - x_d
    z[3::2] = q[:n]
    C = design.C
    z[0] = -float(C[1:] @ z[1:]) / C[0]
    # the law's states, in the names it keeps them under (as the compiled engine does)
    law._eta = z[0]
    law._sigma = -(float(C @ design.A @ z) + float(C @ design.B_f) * force) \
        / design.settings.reaching_beta
    return law, tip, q, x_d


def run_loop(design, model, k_e, steps, deviation=0.0, every=1):
    """Step plant and law ``steps`` times from :func:`equilibrium`, the hub rate off by
    ``deviation`` [rad/s]; return the plant states every ``every`` steps.

    Returns
    -------
    states : ndarray, shape (steps // every + 1, 2 n + 2)
    regime_kept : bool
        The plant stayed in its initial regime (no contact change).
    linear : bool
        |s| stayed inside the boundary layer of the law's saturation.
    """
    law, tip, q, x_d = equilibrium(design, model, k_e)
    plant = wall_plant(model, design.settings.control_period, k_e)
    plant.reset(tip, theta_dot=deviation, q=q)
    start = plant.in_contact
    layer = design.settings.reaching_boundary_layer
    states = [plant.state]
    linear = True
    for k in range(steps):
        x, x_dot, force, q, q_dot = plant.measurements()
        plant.step(law.compute(x, x_dot, q, q_dot, force, x_d, 0.0, 0.0))
        linear = linear and abs(law.state()['s']) < layer
        if (k + 1) % every == 0:
            states.append(plant.state)
    kept = plant.in_contact == start and not plant.contact_events
    return np.array(states), kept, linear


def deviation_growth(design, model, k_e, steps, every=1, deviation=1e-9):
    """|dz_k| / |dz_0| of two runs a hub-rate ``deviation`` apart, and whether both were valid.

    One run stays at the rest point of :func:`equilibrium`, the other starts off it; their
    difference evolves as the analysed sampled loop predicts while both stay in contact (or
    free) and in the linear region of the law.
    """
    reference, kept_a, linear_a = run_loop(design, model, k_e, steps, 0.0, every)
    perturbed, kept_b, linear_b = run_loop(design, model, k_e, steps, deviation, every)
    difference = np.linalg.norm(perturbed - reference, axis=1)
    return difference / difference[0], kept_a and kept_b, linear_a and linear_b


class MeasuredPlant:
    """:class:`FlexiblePlant` at the control period, read as the law reads it.

    Parameters
    ----------
    model : ModalModel
    period : float
        Control period [s] (one plant step per control step).
    k_e : float
        Wall stiffness [N/m]; 0 for no wall.
    x_wall : float
        Wall position [m].
    """

    def __init__(self, model, period, k_e=0.0, x_wall=0.0):
        self.plant = wall_plant(model, period, k_e, x_wall)

    def set_tip(self, x):
        """At rest, undeformed, the tip at ``x`` [m]."""
        self.plant.reset(x)

    @property
    def p(self):
        """The plant state."""
        return self.plant.state

    def measure(self):
        """The measurements of the current instant as a dict."""
        x, x_dot, force, q, q_dot = self.plant.measurements()
        return {'x': x, 'x_dot': x_dot, 'q': q, 'q_dot': q_dot, 'force': force}

    def step(self, u):
        """One control period with ``u`` held."""
        self.plant.step(u)

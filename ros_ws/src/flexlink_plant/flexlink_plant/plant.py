"""Exact stepping of the flexible link against a unilateral wall (no rclpy).

State vector (positions first, then velocities)::

    z = [theta, q_1, ..., q_n, theta', q_1', ..., q_n']      (size 2 n + 2)

(the model order of :meth:`flexlink_plant.model.ModalModel.state_space`, whose matrices the
plant steps) with the hub angular acceleration ``u`` as input (``docs/plant.md``, "The link"
and "State space"). The wall
and its force law are in :mod:`flexlink_plant.contact`: contact holds while the penetration
and the force law are both positive (:func:`~flexlink_plant.contact.in_contact`). In each
regime the dynamics are affine and time-invariant for a command held over the step,

    z' = A_r z + B u + c_r,

so the step is integrated exactly with the matrix exponential of the augmented matrix
``[[A_r, B, c_r], [0, 0, 0], [0, 0, 0]]`` acting on ``[z, u, 1]``. The instants where the
regime changes (contact begins: :func:`~flexlink_plant.contact.contact_margin`
``min(delta, f / k_e)`` crosses zero upwards; contact ends: ``f`` crosses zero downwards) are
located inside the step by a safeguarded Newton search on the exact solution, to
``EVENT_TOLERANCE``, and the step continues in the other regime from there. Inside a step the
exact solution ``exp(M t) w`` is the product of precomputed binary levels
``exp(M step 2^-i)`` over the bits of ``t / step`` on ``2^-EVENT_LEVELS`` (:func:`moved_state`):
matrix-vector products only, so the compiled engine repeats the search bit for bit.
The event functions are sampled on a sub-grid at most a quarter of the fastest period of the
regime apart, so a contact shorter than a step is not missed.

Speed: the full-step propagator of each regime, the tip-position row after the step and the
event rows on the sub-grid are stacked into one matrix, so a step without a regime change
costs one matrix-vector product and a check of the sub-grid values; only when a sub-grid value
lies outside the regime is the event located (the same algorithm as before, from scratch).
"""

import copy
from dataclasses import dataclass
import math
from typing import Any, Mapping, Optional

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import expm

from flexlink_plant.contact import (
    CONTACT, contact_force, contact_margin, FREE, in_contact, locate_crossing, Regime, wall_rows,
    WallParameters)
from flexlink_plant.model import (
    BeamParameters, modal_model, ModalModel, summed_torque, torque_terms)
from flexlink_plant.params import PlantSettings

__all__ = ['WallParameters', 'PlantSample', 'FlexiblePlant', 'PlantDiverged', 'plant_from_values',
           'EVENT_TOLERANCE', 'EVENT_LEVELS', 'EVENT_MIN_DWELL', 'FREE', 'CONTACT', 'Regime',
           'moved_state', 'propagator_levels', 'SteppingData']

#: Accuracy to which a contact change is located inside a step [s].
EVENT_TOLERANCE = 1e-13
#: A regime change closer than this to the previous one is a grazing touch and ignored [s].
_MIN_DWELL = 1e-12
#: The same, for the compiled engine's copy of the search [s].
EVENT_MIN_DWELL = _MIN_DWELL
#: Binary levels of the in-step exponential: a time inside a step is resolved to
#: ``step * 2**-EVENT_LEVELS`` (2.2e-19 s at a 1 ms step: the resolution of t itself).
EVENT_LEVELS = 52
#: Levels kept per process by :func:`propagator_levels` (regime matrices: a sweep's walls).
_LEVEL_LIMIT = 256
_LEVELS: dict = {}


def propagator_levels(matrix: np.ndarray, step_s: float) -> np.ndarray:
    """``expm(matrix * step_s / 2**i)`` for i = 0 .. ``EVENT_LEVELS``, stacked (C order).

    A pure function of its arguments, kept per process (a sweep's plants share the free
    regime's levels, and those of each wall).

    Parameters
    ----------
    matrix : ndarray, shape (m, m)
        The augmented regime matrix [1/s].
    step_s : float
        The plant step [s].

    Returns
    -------
    ndarray, shape (EVENT_LEVELS + 1, m, m)
    """
    key = (matrix.shape, matrix.tobytes(), float(step_s))
    found = _LEVELS.get(key)
    if found is None:
        found = np.ascontiguousarray(np.stack(
            [expm(matrix * (step_s / 2.0 ** i)) for i in range(EVENT_LEVELS + 1)]))
        if len(_LEVELS) >= _LEVEL_LIMIT:
            _LEVELS.clear()
        _LEVELS[key] = found
    return found


def moved_state(levels: np.ndarray, scale: float, w: np.ndarray, t: float) -> np.ndarray:
    """The augmented state ``exp(M t) @ w`` from the binary levels of :func:`propagator_levels`.

    ``t`` [s] (0 <= t <= step) is resolved to ``n = int(t * scale)`` units of
    ``step * 2**-EVENT_LEVELS`` (``scale = 2**EVENT_LEVELS / step``); the levels of the bits of
    ``n`` are applied from the largest to the smallest, one matrix-vector product each.
    """
    n = int(t * scale)
    for i in range(EVENT_LEVELS + 1):
        if (n >> (EVENT_LEVELS - i)) & 1:
            w = levels[i] @ w
    return w


class PlantDiverged(ArithmeticError):
    """The state became non-finite or left the configured bound; the plant stopped."""


@dataclass(frozen=True)
class PlantSample:
    """Everything the plant publishes for one step (simulated time ``t_ns``).

    Attributes
    ----------
    t_ns : int
        Simulated time [ns].
    step : int
        Step index k (t = k * step).
    theta, theta_dot : float
        Hub angle [rad] and rate [rad/s].
    q, q_dot : ndarray
        Modal coordinates [sqrt(kg) m] and rates.
    x, x_dot : float
        Tip coordinate [m] and velocity [m/s].
    force : float
        Wall force on the tip, f >= 0 [N].
    tau : float
        Hub torque needed for the command held over the last step [N m].
    in_contact : bool
        Regime at this instant.
    """

    t_ns: int
    step: int
    theta: float
    theta_dot: float
    q: np.ndarray
    q_dot: np.ndarray
    x: float
    x_dot: float
    force: float
    tau: float
    in_contact: bool


@dataclass(frozen=True)
class SteppingData:
    """The numbers :meth:`FlexiblePlant.step` computes with, for a compiled copy of it.

    Per regime, indexed by :class:`~flexlink_plant.contact.Regime` (``FREE``, ``CONTACT``).

    Attributes
    ----------
    stacked : tuple of ndarray
        The propagator over the step, the tip row after it and the event rows on the
        sub-grid, stacked (C-contiguous): one product per step.
    grid_counts : tuple of int
        Sub-grid points of each regime's step.
    measure_rows : ndarray, shape (3, 2 n + 4)
        Rows of x, x' and the wall's force law on ``w = [z, u, 1]``.
    wall_active : bool
        False: the wall is off and the regime never changes.
    event_stacks : tuple of ndarray
        The event rows and their slopes of each regime (the contact-change search).
    levels : tuple of ndarray
        :meth:`FlexiblePlant.levels` of each regime; zeros of shape (1, 2 n + 4, 2 n + 4)
        when the wall is off (no search runs).
    fastest : tuple of float
        The fastest rate of each regime [1/s] (its sub-grid).
    level_scale : float
        ``2**EVENT_LEVELS / step`` [1/s] (:func:`moved_state`).
    """

    stacked: tuple[np.ndarray, np.ndarray]
    grid_counts: tuple[int, int]
    measure_rows: np.ndarray
    wall_active: bool
    event_stacks: tuple[np.ndarray, np.ndarray]
    levels: tuple[np.ndarray, np.ndarray]
    fastest: tuple[float, float]
    level_scale: float


class FlexiblePlant:
    """The flexible link and the wall, stepped exactly at a fixed step.

    Parameters
    ----------
    model : ModalModel
        Modal model of the link (its ``n_modes`` modes are simulated).
    wall : WallParameters, optional
        The wall (default: the parameter table's); may be changed between steps with
        :meth:`set_wall`.
    step : float
        Step [s]; must be a whole number of nanoseconds.
    state_bound : float
        The plant stops (raises :class:`PlantDiverged`) when an entry of the state, or the tip
        position, exceeds this in magnitude.
    """

    def __init__(self, model: ModalModel, wall: Optional[WallParameters] = None,
                 step: float = 1e-3, state_bound: float = 1e3) -> None:
        if not isinstance(model, ModalModel):
            raise TypeError(f'model must be a ModalModel, found {type(model).__name__}')
        if wall is None:
            wall = WallParameters.defaults()
        if not isinstance(wall, WallParameters):
            raise TypeError(f'wall must be WallParameters, found {type(wall).__name__}')
        step = float(step)
        if not (math.isfinite(step) and step > 0.0):
            raise ValueError(f'step must be finite and > 0, found {step!r}')
        step_ns = int(round(step * 1e9))
        if abs(step_ns - step * 1e9) > 1e-3 or step_ns <= 0:
            raise ValueError(f'step must be a whole number of nanoseconds, found {step!r} s')
        if not (math.isfinite(state_bound) and state_bound > 0):
            raise ValueError(f'state_bound must be finite and > 0, found {state_bound!r}')
        self.model = model
        self.step_ns = step_ns
        self.step_s = step_ns * 1e-9
        self.state_bound = float(state_bound)
        n = model.n_modes
        self.n_states = 2 * n + 2
        # Free dynamics z' = A z + B u + G f and the tip rows x = hx z, x' = hv z.
        ss = model.state_space()
        self._a_free, self._b, self._g = ss.A, ss.B, ss.G
        self._hx, self._hv = ss.hx, ss.hv
        # Hub torque tau = row @ [z, u, 1] + force_gain f.
        self._tau_row, self._tau_force = model.hub_torque_row()
        # Summed term by term in one order, per sample and per column over a run (model.py).
        self._tau_terms = torque_terms(self._tau_row)
        self.diverged: Optional[str] = None
        self.set_wall(wall)
        self.reset(0.0)

    # --- configuration ------------------------------------------------------------------

    def set_wall(self, wall: Optional[WallParameters]) -> None:
        """Change the wall; takes effect from the current instant (next step)."""
        if wall is None:
            wall = WallParameters.defaults()
        if not isinstance(wall, WallParameters):
            raise TypeError(f'wall must be WallParameters, found {type(wall).__name__}')
        self.wall = wall
        size = self.n_states
        aug = self.n_states + 2
        # Event rows on the augmented state w = [z, u, 1]: penetration and force law.
        self._row_penetration, self._row_force = wall_rows(self._hx, self._hv, wall)
        self._matrices = {}
        for regime in Regime:
            matrix = np.zeros((aug, aug))
            matrix[:size, :size] = self._a_free
            matrix[:size, size] = self._b
            if regime == CONTACT:
                # the force law acts on the tip through G
                matrix[:size] += np.outer(self._g, self._row_force)
            self._matrices[regime] = matrix
        k_e = wall.stiffness
        self._force_scale = k_e if k_e > 0 else 1.0
        # Time derivatives of the event rows, d/dt (row @ w(t)) = (row @ M) @ w(t).
        self._event_slopes = {regime: tuple(row @ self._matrices[regime]
                                            for row in self._event_rows(regime))
                              for regime in Regime}
        # The event rows and then their slopes, stacked: one product gives both.
        self._event_stack = {regime: np.ascontiguousarray(np.vstack(
            self._event_rows(regime) + self._event_slopes[regime])) for regime in Regime}
        self._level_scale = 2.0 ** EVENT_LEVELS / self.step_s
        # Fastest rate of each regime [1/s]: sets the sub-grid of the event search.
        self._fastest = {regime: float(np.max(np.abs(np.linalg.eigvals(
            matrix[:size, :size])), initial=0.0)) for regime, matrix in self._matrices.items()}
        self._full_step = {regime: self._propagator_grid(regime, self.step_s)
                           for regime in Regime}
        self._wall_active = wall.active
        # Fast path of step(): rows [propagator; x after the step; event rows on the grid].
        self._stacked = {}
        hx_aug = np.concatenate((self._hx, [0.0, 0.0]))
        for regime, (propagator, grid, times) in self._full_step.items():
            self._stacked[regime] = (np.vstack([propagator, hx_aug @ propagator,
                                                grid.reshape(-1, aug)]), times.size)
        # Measurement rows on w: x, x', the wall force while in contact.
        self._measure_rows = np.vstack([hx_aug, np.concatenate((self._hv, [0.0, 0.0])),
                                        self._row_force])
        if hasattr(self, '_w'):
            self._regime = self._regime_of(self._w)

    def _propagator_grid(self, regime, horizon):
        """Propagator over ``horizon`` and the event rows on a sub-grid of it."""
        matrix = self._matrices[regime]
        count = max(2, int(math.ceil(horizon * self._fastest[regime] / (math.pi / 4.0))) + 1)
        sub = expm(matrix * (horizon / count))
        powers = [sub]
        for _ in range(count - 1):
            powers.append(sub @ powers[-1])
        # grid[r, i] = rows[r] @ powers[i]: event row r after i + 1 sub-steps.
        grid = (np.stack(self._event_rows(regime)) @ np.stack(powers)).transpose(1, 0, 2)
        times = horizon * np.arange(1, count + 1) / count
        return powers[-1], grid, times

    def _event_rows(self, regime):
        if regime == FREE:
            return (self._row_penetration, self._row_force / self._force_scale)
        return (self._row_force / self._force_scale,)

    # --- state --------------------------------------------------------------------------

    def copy(self) -> 'FlexiblePlant':
        """A plant in this one's state and configuration that steps on its own.

        The plant never changes its arrays in place (:meth:`set_wall` and the steps bind new
        ones), so the copy shares its matrices; it copies the list of contact events, which
        the steps extend in place, and its own state vector (a small array, so that no code
        written later can make one plant's state the other's). It steps as a
        ``copy.deepcopy`` of the plant does, without copying the propagators and event grids.
        """
        twin = copy.copy(self)
        twin._w = self._w.copy()
        twin.contact_events = list(self.contact_events)
        return twin

    def reset(self, tip_position: float, theta_dot: float = 0.0, q: Optional[ArrayLike] = None,
              q_dot: Optional[ArrayLike] = None, time_ns: int = 0) -> None:
        """Reset to a state at rest with the link undeformed and the tip at ``tip_position``.

        Parameters
        ----------
        tip_position : float
            Tip coordinate x [m]; theta = x / l when ``q`` is zero.
        theta_dot : float
            Hub rate [rad/s].
        q, q_dot : array_like, optional
            Modal coordinates and rates (default zero); theta is chosen so the tip is at
            ``tip_position``.
        time_ns : int
            Simulated time of the new state [ns].
        """
        n = self.model.n_modes
        q = np.zeros(n) if q is None else np.asarray(q, dtype=float)
        q_dot = np.zeros(n) if q_dot is None else np.asarray(q_dot, dtype=float)
        if q.shape != (n,) or q_dot.shape != (n,):
            raise ValueError(f'q and q_dot must have shape ({n},), found {q.shape} and '
                             f'{q_dot.shape}')
        values = np.concatenate(([tip_position, theta_dot], q, q_dot))
        if not np.all(np.isfinite(values)):
            raise ValueError(f'initial state must be finite, found {values}')
        theta = (tip_position - float(self.model.phi_tip @ q)) / self.model.beam.length
        z = np.concatenate(([theta], q, [theta_dot], q_dot))
        self.set_state(z, time_ns=time_ns)

    def set_state(self, z: ArrayLike, u: float = 0.0, time_ns: int = 0) -> None:
        """Set the full state vector ``z`` (layout in the module docstring)."""
        z = np.asarray(z, dtype=float)
        if z.shape != (self.n_states,):
            raise ValueError(f'state must have shape ({self.n_states},), found {z.shape}')
        if not np.all(np.isfinite(z)):
            raise ValueError('state must be finite')
        if int(time_ns) % self.step_ns:
            raise ValueError(f'time {time_ns} ns is not a multiple of the step {self.step_ns}')
        self._w = np.concatenate((z, [float(u), 1.0]))
        self.step_index = int(time_ns) // self.step_ns
        self.last_command = float(u)
        self.diverged = None
        self._regime = self._regime_of(self._w)
        #: Regime changes so far: (simulated time [s], new regime FREE or CONTACT).
        self.contact_events: list[tuple[float, Regime]] = []

    def _regime_of(self, w):
        if self.wall.active and in_contact(self._row_penetration @ w, self._row_force @ w):
            return CONTACT
        return FREE

    def stepping_data(self) -> SteppingData:
        """The numbers of :meth:`step` with the current wall (:class:`SteppingData`)."""
        aug = self.n_states + 2
        if self._wall_active:
            levels = (self.levels(FREE), self.levels(CONTACT))
        else:
            levels = (np.zeros((1, aug, aug)), np.zeros((1, aug, aug)))
        stacked, events = self._stacked, self._event_stack
        return SteppingData(
            stacked=(np.ascontiguousarray(stacked[FREE][0]),
                     np.ascontiguousarray(stacked[CONTACT][0])),
            grid_counts=(int(stacked[FREE][1]), int(stacked[CONTACT][1])),
            measure_rows=np.ascontiguousarray(self._measure_rows),
            wall_active=bool(self._wall_active),
            event_stacks=(events[FREE], events[CONTACT]), levels=levels,
            fastest=(float(self._fastest[FREE]), float(self._fastest[CONTACT])),
            level_scale=float(self._level_scale))

    @property
    def augmented_state(self) -> np.ndarray:
        """Copy of ``w = [z, u, 1]``, the state :meth:`step` propagates (u: the last command)."""
        return self._w.copy()

    @property
    def regime(self) -> Regime:
        """The regime of the current state (``FREE`` or ``CONTACT``)."""
        return Regime(self._regime)

    def resume(self, w: ArrayLike, regime: Regime, step_index: int,
               last_command: float) -> None:
        """Go on from a state that a compiled copy of :meth:`step` reached.

        Parameters
        ----------
        w : array_like, shape (2 n + 4,)
            The augmented state ``[z, u, 1]`` after step ``step_index``.
        regime : Regime
            Its regime, as the copy decided it (not recomputed: a state on the wall's
            boundary keeps the regime the step left it in).
        step_index : int
            Steps taken.
        last_command : float
            The command held over the last step [rad/s^2].
        """
        w = np.array(w, dtype=float)
        if w.shape != (self.n_states + 2,):
            raise ValueError(f'w must have shape ({self.n_states + 2},), found {w.shape}')
        self._w = w
        self._regime = Regime(int(regime))
        self.step_index = int(step_index)
        self.last_command = float(last_command)

    @property
    def state(self) -> np.ndarray:
        """Copy of the state vector z."""
        return self._w[:self.n_states].copy()

    @property
    def time_ns(self) -> int:
        """Simulated time of the current state [ns]."""
        return self.step_index * self.step_ns

    @property
    def in_contact(self) -> bool:
        """True when the tip is in contact with the wall."""
        return self._regime == CONTACT

    def contact_force(self, z: Optional[ArrayLike] = None) -> float:
        """Wall force f >= 0 at state ``z`` (default: the current state) [N]."""
        if z is None:
            return self._force_of(self._w, self._regime)
        w = np.concatenate((np.asarray(z, dtype=float), [0.0, 1.0]))
        return self._force_of(w, self._regime_of(w))

    def _force_of(self, w, regime):
        return contact_force(self._row_force @ w, regime)

    def measurements(self) -> tuple:
        """Tip measurements of the current instant, as the controller reads them.

        Returns
        -------
        x, x_dot, force : float
            Tip position [m], velocity [m/s] and wall force f >= 0 [N].
        q, q_dot : ndarray, shape (n_modes,)
            Copies of the modal coordinates and rates.
        """
        n = self.model.n_modes
        w = self._w
        x, x_dot, force = (self._measure_rows @ w).tolist()
        force = contact_force(force, self._regime)
        return x, x_dot, force, w[1:n + 1].copy(), w[n + 2:self.n_states].copy()

    def hub_torques(self, states: ArrayLike, commands: ArrayLike, forces: ArrayLike
                    ) -> np.ndarray | float:
        """Hub torque tau = J_tot u + sum_i b_i q_i'' + l f for states of this plant [N m].

        Parameters
        ----------
        states : array_like, shape (m, 2 n + 2) or (2 n + 2,)
            State vectors z (layout in the module docstring).
        commands : array_like, shape (m,) or float
            Hub acceleration u held over the step into each state [rad/s^2].
        forces : array_like, shape (m,) or float
            Wall force f at each state [N].

        Returns
        -------
        ndarray, shape (m,), or float
        """
        states = np.asarray(states, dtype=float)
        if states.shape[-1:] != (self.n_states,):
            raise ValueError(f'states must have {self.n_states} columns, found shape '
                             f'{states.shape}')
        single = states.ndim == 1
        states = np.atleast_2d(states)
        commands = np.broadcast_to(np.asarray(commands, dtype=float), states.shape[:1])
        forces = np.broadcast_to(np.asarray(forces, dtype=float), states.shape[:1])
        torques = np.zeros(states.shape[0])
        term = np.empty_like(torques)  # each term's products, in place (no temporaries)
        for index, coefficient in self._tau_terms:
            column = commands if index == self.n_states else states[:, index]
            torques += np.multiply(coefficient, column, out=term)
        torques += np.multiply(self._tau_force, forces, out=term)
        return float(torques[0]) if single else torques

    def _torque_of(self, w, force):
        """Hub torque at the augmented state ``w`` with wall force ``force`` [N m]."""
        return summed_torque(self._tau_terms, w, self._tau_force, force)

    def sample(self) -> 'PlantSample':
        """The :class:`PlantSample` of the current instant."""
        n = self.model.n_modes
        w = self._w
        x, x_dot, force, q, q_dot = self.measurements()
        return PlantSample(
            t_ns=self.step_index * self.step_ns, step=self.step_index, theta=float(w[0]),
            theta_dot=float(w[n + 1]), q=q, q_dot=q_dot, x=x, x_dot=x_dot, force=force,
            tau=self._torque_of(w, force),
            in_contact=self._regime == CONTACT)

    def energy(self) -> float:
        """Mechanical energy with the hub held still: modes plus wall spring [J].

        ``sum_i (q_i'^2 + omega_i^2 q_i^2) / 2 + k_e delta^2 / 2`` (in contact) plus the
        rigid-body kinetic energy ``J_tot theta'^2 / 2`` and the coupling
        ``theta' sum_i b_i q_i'``. It is conserved when u = 0, the beam and the wall are
        undamped and theta' = 0.
        """
        n = self.model.n_modes
        z = self._w[:self.n_states]
        q, theta_dot, q_dot = z[1:n + 1], z[n + 1], z[n + 2:]
        energy = 0.5 * float(q_dot @ q_dot + (self.model.omega ** 2) @ (q ** 2))
        energy += 0.5 * self.model.beam.total_inertia * theta_dot ** 2
        energy += theta_dot * float(self.model.b @ q_dot)
        if self._regime == CONTACT:
            energy += 0.5 * self.wall.stiffness * float(self._row_penetration @ self._w) ** 2
        return energy

    # --- stepping -----------------------------------------------------------------------

    def step(self, u: float) -> None:
        """Advance one step with the hub acceleration ``u`` held [rad/s^2].

        Raises
        ------
        ValueError
            When ``u`` is not a finite real number (the state is left untouched).
        PlantDiverged
            When the new state is non-finite or out of bound (the state is left at the last
            good value and the plant refuses further steps).
        """
        if type(u) is not float:
            if isinstance(u, bool) or not isinstance(u, (int, float, np.floating, np.integer)):
                raise TypeError(f'command must be a real number, found {type(u).__name__}')
            u = float(u)
        if not math.isfinite(u):
            raise ValueError(f'command must be finite, found {u!r}')
        if self.diverged is not None:
            raise PlantDiverged(self.diverged)
        w = self._w.copy()
        w[self.n_states] = u
        regime = self._regime
        stacked, count = self._stacked[regime]
        size = self.n_states + 2
        out = stacked @ w
        values = out.tolist()
        if self._wall_active:
            grid = values[size + 1:]
            # Python's max and min skip a NaN unless it comes first, and a NaN never counts
            # as a crossing, so these tests decide exactly as the array tests would.
            if regime == FREE:
                # Contact needs penetration and force both > 0 at one sub-grid point.
                inside = max(grid[:count]) <= 0.0 or not any(
                    in_contact(p, f) for p, f in zip(grid[:count], grid[count:]))
            else:
                inside = min(grid) >= 0.0
            if not inside:
                self._step_with_events(w, regime, u, out)
                return
        z = values[:self.n_states]
        bound = self.state_bound
        tip = values[size]
        if not (max(z) <= bound and min(z) >= -bound and abs(tip) <= bound
                and math.isfinite(sum(z))):
            self._finish_step(out[:size], regime, u, [], tip)  # the full check
            return
        self._w = out[:size]
        self.last_command = u
        self.step_index += 1

    def levels(self, regime: Regime) -> np.ndarray:
        """The binary propagator levels of ``regime`` (:func:`propagator_levels`)."""
        return propagator_levels(self._matrices[regime], self.step_s)

    def _moved(self, regime, w, t):
        return moved_state(self.levels(regime), self._level_scale, w, t)

    def _horizon(self, regime, w, horizon):
        """Sub-grid of a horizon: (times, event values (rows, times), state at its end)."""
        count = max(2, int(math.ceil(horizon * self._fastest[regime] / (math.pi / 4.0))) + 1)
        times = horizon * np.arange(1, count + 1) / count
        stack = self._event_stack[regime]
        n_rows = 2 if regime == FREE else 1
        values = np.empty((n_rows, count))
        moved = w
        for i in range(count):
            moved = self._moved(regime, w, float(times[i]))
            values[:, i] = (stack @ moved)[:n_rows]
        return times, values, moved

    def _step_with_events(self, w, regime, u, out):
        """Step from the augmented state ``w``, locating every regime change on the way.

        ``out`` is the step's stacked product (``_stacked[regime] @ w``): the state at the
        end of the step and the event rows on its sub-grid, from the start of the step.
        """
        aug = self.n_states + 2
        remaining = self.step_s
        elapsed = 0.0
        events = []
        just_switched = False
        for attempt in range(64):
            if attempt == 0:
                count = self._stacked[regime][1]
                times = self._full_step[regime][2]
                values = out[aug + 1:].reshape(-1, count)
                end = out[:aug]
            else:
                times, values, end = self._horizon(regime, w, remaining)
            found = self._first_exit(regime, w, values, times, just_switched)
            if found is None:
                w = end
                break
            crossing, moved = found
            w = self._moved(regime, w, crossing) if moved is None else moved
            elapsed += crossing
            remaining = self.step_s - elapsed
            regime = CONTACT if regime == FREE else FREE
            events.append((self.step_index * self.step_s + elapsed, regime))
            just_switched = True
            if remaining <= _MIN_DWELL:
                break
        else:  # pragma: no cover - would need 64 contact changes inside one step
            raise PlantDiverged('more than 64 contact changes inside one step')
        self._finish_step(w, regime, u, events, float((self._measure_rows @ w)[0]))

    def _finish_step(self, w, regime, u, events, tip):
        """Check the new augmented state ``w`` (tip position ``tip``) and commit the step."""
        z = w[:self.n_states]
        bound = self.state_bound
        largest = np.abs(z).max()
        # Written so that NaN fails the test: non-finite states stop the plant too.
        if not (largest <= bound and abs(tip) <= bound):
            self.diverged = (f'state left the bound {bound:g} (or became '
                             f'non-finite) at t = {(self.step_index + 1) * self.step_s:.6f} s: '
                             f'max |z| = {largest:.6g}')
            raise PlantDiverged(self.diverged)
        self._w = w
        self._regime = regime
        self.last_command = u
        self.step_index += 1
        if events:
            self.contact_events.extend(events)

    def _first_exit(self, regime, w, values, times, just_switched):
        """The first regime change inside the horizon, or None.

        ``values`` are the event rows (rows, times) on the horizon's sub-grid ``times``.

        Returns
        -------
        (float, ndarray or None) or None
            Its time from the start of the horizon [s] and, when it was computed on the way,
            the augmented state there (``exp(M t) @ w``, :func:`moved_state`).
        """
        if not self.wall.active:
            return None
        stack = self._event_stack[regime]
        at_start = stack @ w
        if regime == FREE:
            exit_values = contact_margin(values[0], values[1])  # contact when > 0
            start = contact_margin(at_start[0], at_start[1])
            outside = exit_values > 0.0
        else:
            exit_values = values[0]
            start = at_start[0]
            outside = exit_values < 0.0
        hits = np.nonzero(outside)[0]
        if hits.size == 0:
            return None
        index = int(hits[0])
        low = 0.0 if index == 0 else float(times[index - 1])
        high = float(times[index])
        if just_switched and index == 0:
            low = _MIN_DWELL
        levels, scale = self.levels(regime), self._level_scale

        def exit_function(tau):
            """(event function, its time derivative, state) at ``tau`` [s]."""
            moved = moved_state(levels, scale, w, tau)
            rows = stack @ moved
            if regime == FREE:
                penetration, force = rows[0], rows[1]
                active = 0 if penetration <= force else 1  # the smaller one decides
                return (float(contact_margin(penetration, force)), float(rows[2 + active]),
                        moved)
            return float(rows[0]), float(rows[1]), moved

        low_value = exit_function(low)[0] if low > 0.0 else start
        if (regime == FREE and low_value > 0.0) or (regime == CONTACT and low_value < 0.0):
            # Already outside at the start of the bracket: a grazing touch right after a
            # switch. Stay in this regime for the rest of the step.
            return None
        if low_value == 0.0:
            return (None if just_switched else (max(low, _MIN_DWELL), None))
        return locate_crossing(exit_function, low, high, float(low_value),
                               float(exit_values[index]), EVENT_TOLERANCE)


def plant_from_values(values: Mapping[str, Any]) -> 'FlexiblePlant':
    """The plant a node or a batch run simulates for these parameter values.

    Parameters
    ----------
    values : dict
        Parameter name -> value; missing plant parameters take their defaults.

    Returns
    -------
    FlexiblePlant
        ``plant.modes`` modes of the ``beam.*`` link, the ``wall.*`` wall, stepped at
        ``plant.step``, bounded by ``state.max_abs``, reset to ``initial.tip_position``.
    """
    settings = PlantSettings.from_values(values)
    model = modal_model(BeamParameters.from_values(values), settings.plant_modes)
    plant = FlexiblePlant(model, WallParameters.from_values(values), settings.plant_step,
                          settings.state_max_abs)
    plant.reset(settings.initial_tip_position)
    return plant

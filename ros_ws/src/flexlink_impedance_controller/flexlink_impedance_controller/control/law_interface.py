"""The control-law interface: what any controller of the link implements (no rclpy).

A control law turns one control instant's measurement and desired tip trajectory into the hub
angular-acceleration command u [rad/s^2] that the plant holds over the next control period
(over the period after it with ``control.delay_steps = 1``). The run-time core
(:class:`~flexlink_impedance_controller.control.core.ControllerCore`), and through it the
controller
node, ``flexlink batch`` and ``flexlink run``, drive every law through this interface only:

1. ``Law.parameters`` names the parameters the law reads (a
   :class:`~flexlink_msgs_py.params.ParamTable` of the project's
   :class:`~flexlink_msgs_py.params.ParamSpec`: name, default, unit, range, live or read-only);
2. ``Law.check(values, plant_model)`` validates a complete candidate set of values against the
   plant model the controller is closed with and returns ``(design, analysis, warnings)``, or
   raises :class:`~flexlink_impedance_controller.design.placement.DesignError` with a reason that
   names the value and the rule;
3. ``Law(design)`` builds the law for an accepted design, :meth:`ControlLaw.reset` sets it to
   the state it starts from;
4. :meth:`ControlLaw.command` computes u from a :class:`Measurement` and a :class:`Desired`;
5. :meth:`ControlLaw.retune` swaps in a new accepted design between two control instants (live
   parameter changes, the scenario's switch at contact); keeping the command continuous is the
   law's business, :func:`bumpless_state` solves the common case;
6. a law that is linear in the state may describe itself as a :class:`LinearLaw`
   (:meth:`ControlLaw.linear_form`), and :func:`check_linear_loop` then gives it the
   sampled-loop check of the project's design check (free motion and every
   ``validation.contact_stiffness``); :meth:`LinearLaw.checked` is that check with the
   controller's values, what such a law's ``check`` returns;
7. a built-in law also gives its :class:`CompiledForm` (:meth:`ControlLaw.compiled_form`):
   the numbers the compiled engine's copy of its :meth:`ControlLaw.command` reads, and its
   running states as one vector (:meth:`ControlLaw.running_state`), which the engine hands
   back with :meth:`ControlLaw.resume` when the reference objects take over a step. A user's
   law has none; the compiled engine then runs the reference engine (and says so).

A law is chosen with ``controller.law``: a built-in name (:data:`BUILT_IN_LAWS`) or
``package.module:Class`` importable from the environment (:func:`load_law`). See
``docs/writing-a-controller.md``.
"""

from abc import ABC, abstractmethod
from dataclasses import dataclass
import enum
import importlib
import math
import re
from typing import Any, ClassVar, Mapping, NamedTuple, Optional, Sequence, TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexlink_msgs_py.params import ParameterError, ParamTable

from flexlink_impedance_controller.design.closed_loop import interleaved_plant, plant_hold
from flexlink_impedance_controller.design.errors import DesignError

if TYPE_CHECKING:
    from flexlink_plant.model import ModalModel

__all__ = ['ControlLaw', 'Measurement', 'Desired', 'LinearLaw', 'LawError', 'BUILT_IN_LAWS',
           'DEFAULT_LAW', 'load_law', 'check_linear_loop', 'bumpless_state',
           'measurement_vector_size', 'LAW_STATE_KEYS', 'sampled_linear_loop',
           'LinearLoopAnalysis', 'CompiledKind', 'CompiledForm', 'CompiledInstant']

#: ``controller.law`` when none is given: the paper's sliding-mode impedance law.
DEFAULT_LAW = 'sliding_mode'
#: Built-in law names -> ``package.module:Class``.
BUILT_IN_LAWS = {
    DEFAULT_LAW: 'flexlink_impedance_controller.control.sliding_mode:SlidingModeLaw',
    'collocated_pd': 'flexlink_impedance_controller.control.collocated_pd:CollocatedImpedanceLaw',
    'lqr_impedance': 'flexlink_impedance_controller.control.lqr_impedance:LqrImpedanceLaw',
}
#: Keys of :meth:`ControlLaw.state` (NaN where a law has no such value).
LAW_STATE_KEYS = ('s', 'impedance_error', 'eta')

_CLASS_PATH = re.compile(r'[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*'
                         r':[A-Za-z_][A-Za-z0-9_]*')


class LawError(ParameterError):
    """``controller.law`` names no usable law (unknown, not importable, not a law)."""


class Measurement(NamedTuple):
    """One control instant's measurement (what the plant publishes for that step).

    Attributes
    ----------
    theta, theta_dot : float
        Hub angle [rad] and rate [rad/s] (NaN in the node graph for a law whose
        ``needs_hub_state`` is False: the controller then does not subscribe to
        ``joint_states``).
    q, q_dot : ndarray, shape (plant.modes,)
        Modal coordinates [m] and rates [m/s] of every plant mode (float64, a copy the law
        may keep).
    x, x_dot : float
        Tip position [m] and velocity [m/s].
    force : float
        Contact force f >= 0 [N].
    """

    theta: float
    theta_dot: float
    q: NDArray[np.float64]
    q_dot: NDArray[np.float64]
    x: float
    x_dot: float
    force: float


class Desired(NamedTuple):
    """The desired tip trajectory at one control instant: x_d [m], x_d' [m/s], x_d'' [m/s^2]."""

    x_d: float
    x_d_dot: float
    x_d_ddot: float


class CompiledKind(enum.IntEnum):
    """Which built-in law a :class:`CompiledForm` is (the compiled engine's copy to run)."""

    SLIDING_MODE = 0
    COLLOCATED_PD = 1
    LQR_IMPEDANCE = 2


@dataclass(frozen=True)
class CompiledForm:
    """What the compiled engine's copy of a built-in law's :meth:`ControlLaw.command` reads.

    The law's own numbers, not copies of its formulas: the compiled copy
    (``runs/compiled_laws.py``) repeats the law's arithmetic term for term on them.

    Attributes
    ----------
    kind : CompiledKind
    gains : ndarray, shape (g,)
        The law's scalar gains, in the slots its compiled copy names.
    rows : ndarray, shape (r, c)
        The law's matrix of products (C-contiguous; shape (1, 1) when it has none).
    predictor : ndarray or None
        The one-step predictor's matrix (``control.delay_steps = 1``), else None.
    n_design : int
        Modes the law reads (at most ``plant.modes``).
    """

    kind: CompiledKind
    gains: NDArray[np.float64]
    rows: NDArray[np.float64]
    predictor: Optional[NDArray[np.float64]]
    n_design: int


class CompiledInstant(NamedTuple):
    """The last control instant that the compiled engine's copy of a law computed.

    Attributes
    ----------
    measurement : Measurement
    desired : Desired
    before : ndarray
        :meth:`ControlLaw.running_state` that instant started from.
    command : float
        The command u it computed [rad/s^2].
    outputs : tuple of float
        ``(s, impedance_error, eta)`` of that instant (``LAW_STATE_KEYS``; NaN where none).
    """

    measurement: 'Measurement'
    desired: 'Desired'
    before: NDArray[np.float64]
    command: float
    outputs: tuple[float, float, float]


class ControlLaw(ABC):
    """A control law of the link (see the module docstring for the life cycle).

    Class attributes
    ----------------
    name : str
        The law's name in messages.
    parameters : ParamTable
        The parameters the law reads: controller parameters
        (``settings.CONTROLLER_NODE_SPECS``) and the law's own, named
        ``<name>.<parameter>`` (:mod:`.law_parameters`), which the one parameter route then
        carries for this law.
    needs_hub_state : bool
        True when :meth:`command` reads ``theta`` / ``theta_dot`` (the controller node then
        subscribes to ``joint_states``).
    starts_from_measurement : bool
        True (the default) when the run-time core calls :meth:`reset` with the first
        measurement, just before the first :meth:`command`; a law whose states start at
        zero whatever the plant does (the sliding-mode law) sets it False.
    tunable : dict
        What ``flexlink tune`` may tune for the law: a live float parameter of
        ``parameters`` -> (low, high) inside its rule (:mod:`.law_tuner`; the law must give
        its :meth:`linear_form`). Empty (the default): tune refuses the law. The sliding-mode
        law is tuned by its own tuner (its vibration poles, :mod:`.tune`).

    Parameters
    ----------
    design : object
        The first item that :meth:`check` returned for the values the law runs with.
    """

    name: ClassVar[str] = ''
    parameters: ClassVar[ParamTable]
    needs_hub_state: ClassVar[bool] = True
    starts_from_measurement: ClassVar[bool] = True
    tunable: ClassVar[dict[str, tuple[float, float]]] = {}

    @classmethod
    @abstractmethod
    def check(cls, values: Mapping[str, Any], plant_model: 'ModalModel'
              ) -> tuple[Any, Any, list[str]]:
        """Validate a complete candidate set of values; return ``(design, analysis, warnings)``.

        Parameters
        ----------
        values : dict
            Every controller parameter (validated by its spec) -> value.
        plant_model : ModalModel
            The plant the loop is closed with (``plant.modes`` modes of the ``beam.*`` link).

        Returns
        -------
        design : object
            What the law is built from (:meth:`__init__`, :meth:`retune`).
        analysis : object or None
            The sampled-loop analysis (a ``DesignAnalysis``, :func:`check_linear_loop`'s
            result), or None.
        warnings : list of str
            Accepted with a warning (for example an unstable contact loop with
            ``validation.strict`` false).

        Raises
        ------
        DesignError
            Naming the value and the rule it breaks.
        """

    @abstractmethod
    def __init__(self, design: Any) -> None:
        """Build the law for an accepted design."""

    @abstractmethod
    def reset(self, start: Optional[Measurement] = None) -> None:
        """Set the law's states to those it starts from (``start``: the first measurement)."""

    @abstractmethod
    def command(self, measurement: Measurement, desired: Desired) -> float:
        """The hub acceleration command u [rad/s^2] of this control instant.

        Called once per control instant, in time order; the law advances its own states
        here. A non-finite u, or an exception, is a fault: the plant's command gate holds the
        last valid command and counts it.
        """

    @classmethod
    def linear_form(cls, design: Any, plant_model: 'ModalModel') -> Optional['LinearLaw']:
        """The law as a :class:`LinearLaw` for ``design`` and ``plant_model``, or None.

        A law linear in the measurement (in a region around the rest point) gives it; the
        sampled-loop analysis (:func:`check_linear_loop`, :func:`sampled_linear_loop`) then
        applies to it. The default: None (not linear, or not said).
        """
        return None

    def retune(self, design: Any) -> dict[str, Any]:
        """Swap in a new accepted design between two control instants.

        The default rebuilds the law and is not bumpless; a law with states overrides it
        (see :func:`bumpless_state`).

        Returns
        -------
        dict
            At least ``bumpless`` (bool).
        """
        type(self).__init__(self, design)
        return {'bumpless': False}

    def state(self) -> dict[str, float]:
        """The law's values of the last step, ``LAW_STATE_KEYS`` (NaN where it has none).

        ``s`` (a sliding variable) [m/s], ``impedance_error`` [N], ``eta`` (an integral
        state) [N s]: carried on ``controller_state`` and in the bag.
        """
        return dict.fromkeys(LAW_STATE_KEYS, math.nan)

    def last_step(self) -> tuple[float, ...]:
        """:meth:`state` as a tuple in the order of ``LAW_STATE_KEYS``."""
        state = self.state()
        return tuple(state[key] for key in LAW_STATE_KEYS)

    def compiled_form(self) -> Optional[CompiledForm]:
        """The numbers of the compiled engine's copy of :meth:`command`, or None (default).

        Only the built-in laws give one; for any other law the compiled engine runs the
        reference engine.
        """
        return None

    def running_state(self) -> NDArray[np.float64]:
        """The states :meth:`command` advances, as one vector (laws with a compiled form).

        Raises
        ------
        NotImplementedError
            For a law without a :meth:`compiled_form` (the default).
        """
        raise NotImplementedError(f'{type(self).__name__} has no compiled form')

    def resume(self, state: NDArray[np.float64], last: CompiledInstant) -> None:
        """Be the law that computed ``last`` with its own :meth:`command` and left ``state``.

        The compiled engine calls it before the reference objects take over a step, so that
        :meth:`retune`, :meth:`state` and the next :meth:`command` see what they would have
        seen had the law run every instant itself.

        Raises
        ------
        NotImplementedError
            For a law without a :meth:`compiled_form` (the default).
        """
        raise NotImplementedError(f'{type(self).__name__} has no compiled form')


def load_law(name: str) -> type[ControlLaw]:
    """The law class that ``controller.law = name`` names.

    Parameters
    ----------
    name : str
        A built-in name (:data:`BUILT_IN_LAWS`) or ``package.module:Class``.

    Returns
    -------
    type
        A concrete subclass of :class:`ControlLaw`.

    Raises
    ------
    LawError
        One line naming the law and what is wrong: unknown name, a module that fails to
        import (with its error), no such class, or a class that does not implement the
        interface.
    """
    label = f'controller.law = {name!r}'
    if not isinstance(name, str):
        raise LawError(f'{label} refused: must be a string')
    path = BUILT_IN_LAWS.get(name, name)
    if not _CLASS_PATH.fullmatch(path):
        raise LawError(f'{label} refused: unknown law; expected one of '
                       f'{", ".join(sorted(BUILT_IN_LAWS))} or package.module:Class')
    module_name, class_name = path.split(':')
    try:
        module = importlib.import_module(module_name)
    except Exception as error:  # any import failure of a user's module is reported
        reason = ' '.join(f'{type(error).__name__}: {error}'.split())
        raise LawError(f'{label} refused: module {module_name} fails to import ({reason})') \
            from None
    cls = getattr(module, class_name, None)
    if cls is None:
        raise LawError(f'{label} refused: module {module_name} has no {class_name}')
    if not (isinstance(cls, type) and issubclass(cls, ControlLaw)):
        raise LawError(f'{label} refused: {class_name} does not implement the control-law '
                       'interface (not a subclass of '
                       'flexlink_impedance_controller.control.law_interface.ControlLaw)')
    missing = sorted(getattr(cls, '__abstractmethods__', ()))
    if missing:
        raise LawError(f'{label} refused: {class_name} does not implement '
                       f'{", ".join(missing)} of the control-law interface')
    if not isinstance(getattr(cls, 'parameters', None), ParamTable):
        raise LawError(f'{label} refused: {class_name}.parameters must be a ParamTable')
    from flexlink_impedance_controller.control.law_parameters import check_own_specs
    check_own_specs(cls, label)  # a law's own parameters: <law name>.<parameter>
    return cls


def measurement_vector_size(n_modes: int) -> int:
    """Length of the measurement vector of :class:`LinearLaw` for ``n_modes`` plant modes."""
    return 5 + 2 * int(n_modes)


@dataclass(frozen=True)
class LinearLaw:
    """A law linear in the measurement, as a discrete state space over one control period.

    ``xi_{k+1} = A xi_k + B y_k``, ``u_k = C xi_k + D y_k`` with the measurement vector
    ``y = [theta, theta', x, x', f, q_1..q_N, q_1'..q_N']`` (N plant modes, tip position and
    force about the linearisation point; the desired trajectory, which does not change the
    loop's stability, is left out). A law without states has ``A`` of shape (0, 0).

    Attributes
    ----------
    A : ndarray, shape (m, m)
    B : ndarray, shape (m, 5 + 2N)
    C : ndarray, shape (m,)
    D : ndarray, shape (5 + 2N,)
        The gain row on the measurement.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]

    @classmethod
    def static(cls, row: ArrayLike) -> 'LinearLaw':
        """A law without states, ``u = row . y``."""
        row = np.asarray(row, dtype=float)
        return cls(np.zeros((0, 0)), np.zeros((0, row.size)), np.zeros(0), row)

    def checked(self, design: Any, values: Mapping[str, Any], plant_model: 'ModalModel',
                name: str = 'the law') -> tuple[Any, 'LinearLoopAnalysis', list[str]]:
        """What :meth:`ControlLaw.check` returns for a law whose linear form this is.

        :func:`check_linear_loop` with the controller's own values (``control.period``,
        ``validation.contact_stiffness``, ``validation.strict``, ``control.delay_steps``).

        Parameters
        ----------
        design : object
            The law's design (returned first, unchanged).
        values : dict
            The candidate controller values.
        plant_model : ModalModel
        name : str
            The law's name in messages.

        Returns
        -------
        (object, LinearLoopAnalysis, list of str)
            ``(design, analysis, warnings)``.

        Raises
        ------
        DesignError
            As :func:`check_linear_loop`.
        """
        analysis, warnings = check_linear_loop(
            self, plant_model, values['control.period'], values['validation.contact_stiffness'],
            values['validation.strict'], values['control.delay_steps'], name)
        return design, analysis, warnings


def _measurement_map(plant_model: 'ModalModel', contact_stiffness: float) -> NDArray[np.float64]:
    """y = Cy p for the interleaved plant state p (force = k_e x against a wall at x = 0)."""
    _, _, _, Cx, Cv = interleaved_plant(plant_model)
    n = plant_model.n_modes
    size = 2 * n + 2
    Cy = np.zeros((measurement_vector_size(n), size))
    Cy[0, 0] = 1.0
    Cy[1, 1] = 1.0
    Cy[2] = Cx
    Cy[3] = Cv
    Cy[4] = contact_stiffness * Cx
    for i in range(n):
        Cy[5 + i, 2 + 2 * i] = 1.0
        Cy[5 + n + i, 3 + 2 * i] = 1.0
    return Cy


def sampled_linear_loop(linear: LinearLaw, plant_model: 'ModalModel', contact_stiffness: float,
                        period: float, delay_steps: int = 0) -> NDArray[np.float64]:
    """Transition matrix over one period of the plant closed by a :class:`LinearLaw`.

    The plant is held over the period (:func:`.closed_loop.plant_hold`, the wall spring acting
    inside it); with ``delay_steps = 1`` the command computed at instant k is held over the
    next period (the loop's state carries it).

    Returns
    -------
    ndarray
        Phi over ``[p, (u held), xi]``.
    """
    Ad, Bd = plant_hold(plant_model, contact_stiffness, period)
    Cy = _measurement_map(plant_model, contact_stiffness)
    A, B, C, D = (np.atleast_2d(linear.A), np.atleast_2d(linear.B), np.asarray(linear.C),
                  np.asarray(linear.D))
    m = A.shape[0] if linear.A.size else 0
    expected = Cy.shape[0]
    if D.shape != (expected,) or (m and (B.shape != (m, expected) or C.shape != (m,))):
        raise DesignError(f'the linear law has the wrong shape for {plant_model.n_modes} plant '
                          f'modes: D {D.shape}, expected ({expected},)')
    p = Ad.shape[0]
    DC = D @ Cy  # u = DC p + C xi
    if delay_steps:
        phi = np.zeros((p + 1 + m, p + 1 + m))
        phi[:p, :p] = Ad
        phi[:p, p] = Bd
        phi[p, :p] = DC
        if m:
            phi[p, p + 1:] = C
            phi[p + 1:, :p] = B @ Cy
            phi[p + 1:, p + 1:] = A
        return phi
    phi = np.zeros((p + m, p + m))
    phi[:p, :p] = Ad + np.outer(Bd, DC)
    if m:
        phi[:p, p:] = np.outer(Bd, C)
        phi[p:, :p] = B @ Cy
        phi[p:, p:] = A
    return phi


@dataclass(frozen=True)
class LinearLoopAnalysis:
    """The sampled loops of a :class:`LinearLaw`: spectral radius per wall stiffness.

    Attributes
    ----------
    contact_stiffnesses : tuple of float
        0 (free motion) first, then ``validation.contact_stiffness`` [N/m].
    spectral_radii : tuple of float
        Largest eigenvalue modulus of each transition matrix [-].
    """

    contact_stiffnesses: tuple[float, ...]
    spectral_radii: tuple[float, ...]

    @property
    def free_spectral_radius(self) -> float:
        """Spectral radius of the free-motion loop [-]."""
        return self.spectral_radii[0]


def check_linear_loop(linear: LinearLaw, plant_model: 'ModalModel', period: float,
                      contact_stiffnesses: Sequence[float], strict: bool = True,
                      delay_steps: int = 0, name: str = 'the law'
                      ) -> tuple[LinearLoopAnalysis, list[str]]:
    """The design check of a linear law: the sampled loop stable free and against each wall.

    Parameters
    ----------
    linear : LinearLaw
    plant_model : ModalModel
    period : float
        ``control.period`` [s].
    contact_stiffnesses : sequence of float
        ``validation.contact_stiffness`` [N/m].
    strict : bool
        ``validation.strict``: an unstable contact loop refuses (else it is a warning).
    delay_steps : int
        ``control.delay_steps``.
    name : str
        The law's name in messages.

    Returns
    -------
    (LinearLoopAnalysis, list of str)
        The analysis and the warnings.

    Raises
    ------
    DesignError
        An unstable free-motion loop, or (strict) an unstable contact loop, naming the
        spectral radius, the wall and the period.
    """
    stiffnesses = (0.0,) + tuple(float(k) for k in contact_stiffnesses)
    radii: list[float] = []
    for k_e in stiffnesses:
        phi = sampled_linear_loop(linear, plant_model, k_e, period, delay_steps)
        radii.append(float(np.max(np.abs(np.linalg.eigvals(phi)))) if phi.size else 0.0)
    at = f'control.period = {period:g} s'
    if delay_steps:
        at += f' with control.delay_steps = {delay_steps}'
    if not radii[0] < 1.0:
        raise DesignError(f'{name}: sampled free-motion closed loop unstable at {at}: '
                          f'spectral radius {radii[0]:.6f} >= 1')
    warnings: list[str] = []
    for k_e, radius in zip(stiffnesses[1:], radii[1:]):
        if radius < 1.0:
            continue
        message = (f'{name}: sampled contact closed loop unstable for k_e = {k_e:g} N/m at '
                   f'{at}: spectral radius {radius:.6f} >= 1')
        if strict:
            raise DesignError(message + '; set validation.strict = false to accept')
        warnings.append(message)
    return LinearLoopAnalysis(stiffnesses, tuple(radii)), warnings


def bumpless_state(previous_command: float, command_without_state: float,
                   state_gain: float, name: str = 'state') -> float:
    """The value of a law's integral state that keeps its command continuous.

    The common case of a live change: the new law's command is
    ``u = command_without_state + state_gain * xi``, linear in one integral state ``xi``;
    the ``xi`` that gives the command the old law gave is returned.

    Parameters
    ----------
    previous_command : float
        The old law's command at the last measurement [rad/s^2].
    command_without_state : float
        The new law's command at the same measurement with ``xi = 0`` [rad/s^2].
    state_gain : float
        du/dxi of the new law (nonzero).
    name : str
        The state's name in the message.

    Raises
    ------
    ValueError
        When ``state_gain`` is zero or not finite (the command cannot be matched).
    """
    if not (math.isfinite(state_gain) and state_gain != 0.0):
        raise ValueError(f'bumpless transfer impossible: the command does not depend on '
                         f'{name} (gain {state_gain!r})')
    return (previous_command - command_without_state) / state_gain

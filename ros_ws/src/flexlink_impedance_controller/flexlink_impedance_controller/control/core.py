"""The controller's run-time core, shared by the controller node and the batch engine (no rclpy).

:class:`ControllerCore` owns the active design and the control law that ``controller.law``
names (:mod:`.law_interface`; the paper's sliding-mode law by default). Parameter changes are
validated (:meth:`ControllerCore.validate`: the law's own check, for the sliding-mode law the
design, sampled free-motion stability, contact stability against
``validation.contact_stiffness``), staged (:meth:`ControllerCore.stage`) and swapped in at the
start of the next control step (never inside one) through the law's ``retune`` (bumpless for
the sliding-mode law). Both the ROS node and ``flexlink batch`` drive this class in the same
order, so their numbers agree.

A law that raises, or returns a command that is not a finite number, gives the command NaN:
the plant's command gate refuses it, holds the last valid command and counts the fault, in
every engine; the core counts it too (:attr:`ControllerCore.faults`).
"""

import math
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from flexlink_msgs_py.lockstep import SamplingGrid
from flexlink_msgs_py.params import ParameterError, ParamTable
from flexlink_plant.model import BeamParameters, modal_model, ModalModel

from flexlink_impedance_controller.design.closed_loop import DesignAnalysis
from flexlink_impedance_controller.control.law_interface import (
    ControlLaw, Desired, LawError, load_law, Measurement)
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import (
    check_plant_modes, CONTROLLER_NODE_SPECS, ControllerSettings)
from flexlink_impedance_controller.control.law_parameters import own_specs

__all__ = ['ControllerCore', 'design_for_values']

_NODE_TABLE = ParamTable(CONTROLLER_NODE_SPECS)


def design_for_values(values: Mapping[str, Any], plant_model: ModalModel | None = None
                      ) -> tuple[Any, Any, list[str]]:
    """Validate a controller's parameter values and design for them.

    The one place where the cross-parameter rules of the controller are checked: every
    value against its spec, the vibration poles against ``design.modes``, ``control.period``
    a whole multiple of ``plant.step``, ``plant.modes >= design.modes``, ``controller.law``
    a law (:func:`~flexlink_impedance_controller.control.law_interface.load_law`), then the law's
    own
    check (for the sliding-mode law the design and its sampled closed loop,
    :func:`~flexlink_impedance_controller.design.acceptance.check_design`).

    Parameters
    ----------
    values : dict
        Parameter name -> value (``CONTROLLER_NODE_SPECS`` and the law's own parameters,
        :mod:`.law_parameters`; missing ones default, others are ignored).
    plant_model : ModalModel, optional
        The plant the sampled loop is checked with (default: ``plant.modes`` modes of the
        ``beam.*`` link).

    Returns
    -------
    (object, object, list of str)
        The law's design (a ``SurfaceDesign`` for the sliding-mode law), its analysis (a
        ``DesignAnalysis``) and the warnings (contact instabilities accepted because
        ``validation.strict`` is false).

    Raises
    ------
    DesignError
        Naming the parameter, eigenvalue or condition that failed.
    """
    try:
        full = _NODE_TABLE.validate(values)
        settings = ControllerSettings.from_values(full)
        beam = BeamParameters.from_values(full)
        SamplingGrid.from_seconds(full['plant.step'], full['control.period'])
        check_plant_modes(full['plant.modes'], settings.design_modes)
        law = load_law(full['controller.law'])
        full.update(_own_table(law).validate(values))
    except ParameterError as error:
        raise DesignError(str(error)) from None
    if plant_model is None:
        plant_model = modal_model(beam, full['plant.modes'])
    return _law_check(law, full, plant_model)


def _own_table(law: type[ControlLaw]) -> ParamTable:
    """The law's own parameters (:func:`.law_parameters.own_specs`) as a table."""
    return ParamTable(own_specs(law))


def _law_check(law: type[ControlLaw], values: Mapping[str, Any], plant_model: ModalModel
               ) -> tuple[Any, Any, list[str]]:
    """``law.check``; anything but a refusal from a user's law is reported as its fault."""
    try:
        checked = law.check(values, plant_model)
    except DesignError:
        raise
    except Exception as error:
        raise DesignError(f'controller.law = {values["controller.law"]!r}: its check failed '
                          f'({type(error).__name__}: {error})') from None
    if not (isinstance(checked, tuple) and len(checked) == 3
            and isinstance(checked[2], list)):
        raise DesignError(f'controller.law = {values["controller.law"]!r}: its check must '
                          'return (design, analysis, warnings), found '
                          f'{type(checked).__name__}')
    return checked


class ControllerCore:
    """Design, validation and the control law for one controller.

    Parameters
    ----------
    values : dict
        Parameter name -> value for ``CONTROLLER_NODE_SPECS`` and the law's own parameters
        (missing ones default).
    checked : tuple, optional
        ``(design, analysis, warnings)`` of :func:`design_for_values` for exactly these
        values, when the caller already has it (it is not designed twice).

    Raises
    ------
    DesignError
        When the initial values do not give an acceptable design.
    """

    def __init__(self, values: Mapping[str, Any],
                 checked: tuple[Any, Any, list[str]] | None = None) -> None:
        try:
            self.values = _NODE_TABLE.validate(values)
            #: The law's class (``controller.law``, read-only: the same for the whole run).
            self.law_class = load_law(self.values['controller.law'])
            self.values.update(_own_table(self.law_class).validate(values))
        except (ParameterError, LawError) as error:
            raise DesignError(str(error)) from None
        self.law_name = self.values['controller.law']
        if checked is None:
            checked = self.validate(self.values)
        self.design, self.analysis, self.warnings = checked
        try:
            self.law = self.law_class(self.design)
        except Exception as error:
            raise DesignError(f'controller.law = {self.law_name!r}: the law cannot be built '
                              f'({type(error).__name__}: {error})') from None
        self.grid = SamplingGrid.from_seconds(self.values['plant.step'],
                                              self.values['control.period'])
        self.version = 1
        self._staged: tuple[dict[str, Any], tuple[Any, Any, list[str]]] | None = None
        #: Commands the law could not give (it raised, or gave a non-finite number).
        self.faults = 0
        #: What went wrong the last time (one line naming the law), or None.
        self.last_fault: str | None = None
        self._failed = False
        # u, x_d, e of the last command
        self._last: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self._fresh = True  # no command computed yet: the law is reset with the first input

    @property
    def needs_hub_state(self) -> bool:
        """True when the law reads the hub angle and rate."""
        return bool(self.law_class.needs_hub_state)

    def describe(self) -> str:
        """One line on the active design (the controller node logs it at start)."""
        analysis = self.analysis
        if isinstance(analysis, DesignAnalysis):
            return (f'design on {self.design.n_design} modes, C B = {self.design.CB:.6g}, '
                    f'sampled free-motion spectral radius '
                    f'{analysis.free.sampled_spectral_radius:.6f} at '
                    f'{self.values["control.period"]:g} s')
        radius = getattr(analysis, 'free_spectral_radius', None)
        line = f'control law {self.law_name}'
        if radius is not None:
            line += (f', sampled free-motion spectral radius {radius:.6f} at '
                     f'{self.values["control.period"]:g} s')
        return line

    def _plant_model(self, values: Mapping[str, Any]) -> ModalModel:
        return modal_model(BeamParameters.from_values(values), values['plant.modes'])

    def validate(self, values: Mapping[str, Any]) -> tuple[Any, Any, list[str]]:
        """Design for ``values`` and check it; return ``(design, analysis, warnings)``.

        See :func:`design_for_values`.

        Raises
        ------
        DesignError
            With the parameter, eigenvalue or condition that failed.
        """
        try:
            model = self._plant_model(_NODE_TABLE.validate(values))
        except ParameterError as error:
            raise DesignError(str(error)) from None
        return design_for_values(values, model)

    def is_control_instant(self, t_ns: int) -> bool:
        """True when the state stamped ``t_ns`` [ns] gets a command (a control instant)."""
        return self.grid.is_control_instant(t_ns)

    def stage(self, values: Mapping[str, Any],
              checked: tuple[Any, Any, list[str]] | None = None) -> None:
        """Stage new values; they take effect at the start of the next :meth:`compute`.

        Parameters
        ----------
        values : dict
            Complete new parameter values.
        checked : tuple, optional
            ``(design, analysis, warnings)`` from :meth:`validate` for exactly these values,
            to avoid designing twice.
        """
        full = dict(self.values)
        full.update(values)
        if full == self.values and self._staged is None:
            return  # nothing changes: keep the running design and its version
        if checked is None:
            checked = self.validate(full)
        self._staged = (full, checked)

    def try_set(self, changes: Mapping[str, Any]) -> tuple[bool, str]:
        """Validate and stage ``changes``; return ``(accepted, reason)``.

        Used by the batch engine in place of a SetParameters call.
        """
        full = dict(self.values)
        full.update(changes)
        try:
            checked = self.validate(full)
        except (DesignError, ValueError, TypeError) as error:
            return False, str(error)
        self.stage(full, checked)
        return True, '; '.join(checked[2])

    @property
    def started(self) -> bool:
        """True once :meth:`compute` has been called (the law was reset with its first input)."""
        return not self._fresh

    @property
    def pending(self) -> bool:
        """True when a staged design waits for the next step."""
        return self._staged is not None

    def _swap(self) -> None:
        values, (design, analysis, warnings) = self._staged  # type: ignore[misc]  # staged
        self._staged = None
        self.law.retune(design)
        self.values, self.design, self.analysis, self.warnings = values, design, analysis, \
            warnings
        self.version += 1

    def compute(self, x: float, x_dot: float, q: NDArray[np.float64], q_dot: NDArray[np.float64],
                force: float,
                x_d: float, x_d_dot: float, x_d_ddot: float, theta: float = math.nan,
                theta_dot: float = math.nan) -> float:
        """One control step: swap in a staged design, then compute the command.

        Parameters
        ----------
        x, x_dot : float
            Tip position [m] and velocity [m/s].
        q, q_dot : ndarray
            Modal coordinates and rates of every plant mode.
        force : float
            Contact force [N].
        x_d, x_d_dot, x_d_ddot : float
            Desired tip position [m], velocity [m/s] and acceleration [m/s^2].
        theta, theta_dot : float
            Hub angle [rad] and rate [rad/s] (NaN when not measured: a law whose
            ``needs_hub_state`` is False).

        Returns
        -------
        float
            Hub acceleration u [rad/s^2]; NaN when the law raised or gave a non-finite
            command (a fault: :attr:`faults`, :attr:`last_fault`).
        """
        if self._staged is not None:
            self._swap()
        measurement = Measurement(theta, theta_dot, q, q_dot, x, x_dot, force)
        try:
            if self._fresh:
                self._fresh = False
                if self.law_class.starts_from_measurement:
                    self.law.reset(measurement)
            u = float(self.law.command(measurement, Desired(x_d, x_d_dot, x_d_ddot)))
        except Exception as error:  # a law's fault must not stop the controller
            return self._fault(f'{type(error).__name__}: {error}')
        if not math.isfinite(u):
            return self._fault(f'command u = {u!r} is not finite')
        self._failed = False
        self._last = (u, x_d, x - x_d)
        return u

    def _fault(self, reason: str) -> float:
        self.faults += 1
        self.last_fault = f'controller.law {self.law_name}: {" ".join(reason.split())}'
        self._failed = True
        self._last = (math.nan, math.nan, math.nan)
        return math.nan

    def last_outputs(self) -> tuple[float, ...]:
        """``(s, impedance_error, eta)`` of the last step (NaN after a fault)."""
        if self._failed:
            return (math.nan, math.nan, math.nan)
        return tuple(self.law.last_step()[:3])

    def controller_state(self) -> dict[str, float]:
        """Values for ``controller_state`` (``contract.CONTROLLER_STATE_FIELDS``)."""
        nan = math.nan
        state = {'s': nan, 'impedance_error': nan, 'eta': nan}
        u, x_d, e = self._last
        state.update(u=u, x_d=x_d, e=e)
        if not self._failed:
            state.update(self.law.state())
        return {'s': state['s'], 'impedance_error': state['impedance_error'],
                'eta': state['eta'], 'u': state['u'], 'gains_version': float(self.version),
                'contact_unstable': 1.0 if self.warnings else 0.0, 'e': state['e'],
                'x_d': state['x_d']}

"""The controller's run-time core, shared by the controller node and the batch engine (no rclpy).

:class:`ControllerCore` owns the active design and the sliding-mode law. Parameter changes are
validated (:meth:`ControllerCore.validate`: design, sampled free-motion stability, contact
stability against ``validation.contact_stiffness``), staged (:meth:`ControllerCore.stage`)
and swapped in at the start of the next control step (never inside one) with bumpless
transfer. Both the ROS node and ``flexlink batch`` drive this class in the same order, so their
numbers agree.
"""

from flexlink_msgs_py.lockstep import SamplingGrid
from flexlink_msgs_py.params import ParameterError, ParamTable
from flexlink_plant.model import BeamParameters, modal_model

from .design import check_design, DesignError
from .law import SlidingModeLaw
from .settings import check_plant_modes, CONTROLLER_NODE_SPECS, ControllerSettings

__all__ = ['ControllerCore', 'design_for_values']

_NODE_TABLE = ParamTable(CONTROLLER_NODE_SPECS)


def design_for_values(values, plant_model=None):
    """Validate a controller's parameter values and design for them.

    The one place where the cross-parameter rules of the controller are checked: every
    value against its spec, the vibration poles against ``design.modes``, ``control.period``
    a whole multiple of ``plant.step``, ``plant.modes >= design.modes``, then the design and
    its sampled closed loop (:func:`~flexlink_impedance_controller.design.check_design`).

    Parameters
    ----------
    values : dict
        Parameter name -> value (``CONTROLLER_NODE_SPECS``; missing ones default, others are
        ignored).
    plant_model : ModalModel, optional
        The plant the sampled loop is checked with (default: ``plant.modes`` modes of the
        ``beam.*`` link).

    Returns
    -------
    (SurfaceDesign, DesignAnalysis, list of str)
        The design, its analysis and the warnings (contact instabilities accepted because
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
    except ParameterError as error:
        raise DesignError(str(error)) from None
    if plant_model is None:
        plant_model = modal_model(beam, full['plant.modes'])
    return check_design(beam, settings, plant_model)


class ControllerCore:
    """Design, validation and the control law for one controller.

    Parameters
    ----------
    values : dict
        Parameter name -> value for ``CONTROLLER_NODE_SPECS`` (missing ones default).
    checked : tuple, optional
        ``(design, analysis, warnings)`` of :func:`design_for_values` for exactly these
        values, when the caller already has it (it is not designed twice).

    Raises
    ------
    DesignError
        When the initial values do not give an acceptable design.
    """

    def __init__(self, values, checked=None):
        try:
            self.values = _NODE_TABLE.validate(values)
        except ParameterError as error:
            raise DesignError(str(error)) from None
        if checked is None:
            checked = self.validate(self.values)
        self.design, self.analysis, self.warnings = checked
        self.law = SlidingModeLaw(self.design)
        self.grid = SamplingGrid.from_seconds(self.values['plant.step'],
                                              self.values['control.period'])
        self.version = 1
        self._staged = None

    def _plant_model(self, values):
        return modal_model(BeamParameters.from_values(values), values['plant.modes'])

    def validate(self, values):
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

    def is_control_instant(self, t_ns):
        """True when the state stamped ``t_ns`` [ns] gets a command (a control instant)."""
        return self.grid.is_control_instant(t_ns)

    def stage(self, values, checked=None):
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

    def try_set(self, changes):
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
    def pending(self):
        """True when a staged design waits for the next step."""
        return self._staged is not None

    def _swap(self):
        values, (design, analysis, warnings) = self._staged
        self._staged = None
        self.law.redesign(design)
        self.values, self.design, self.analysis, self.warnings = values, design, analysis, \
            warnings
        self.version += 1

    def compute(self, x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot):
        """One control step: swap in a staged design, then compute the command.

        Returns
        -------
        float
            Hub acceleration u [rad/s^2].
        """
        if self._staged is not None:
            self._swap()
        return self.law.compute(x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot)

    def controller_state(self):
        """Values for ``controller_state`` (``contract.CONTROLLER_STATE_FIELDS``)."""
        state = self.law.state()
        return {'s': state['s'], 'impedance_error': state['impedance_error'],
                'eta': state['eta'], 'u': state['u'], 'gains_version': float(self.version),
                'contact_unstable': 1.0 if self.warnings else 0.0, 'e': state['e'],
                'x_d': state['x_d']}

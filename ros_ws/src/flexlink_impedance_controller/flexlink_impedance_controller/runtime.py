"""The controller's run-time core, shared by the controller node and the batch engine (no rclpy).

:class:`ControllerCore` owns the active design and the sliding-mode law. Parameter changes are
validated (:meth:`ControllerCore.validate`: design, sampled free-motion stability, contact
stability against ``validation.contact_stiffness``), staged (:meth:`ControllerCore.stage`)
and swapped in at the start of the next control step (never inside one) with bumpless
transfer. Both the ROS node and ``flexlink batch`` drive this class in the same order, so their
numbers agree.
"""

from flexlink_msgs_py.params import ParameterError, validate_value
from flexlink_plant.model import ModalModel
from flexlink_plant.params import BEAM_SPECS, beam_from_values, PLANT_SPECS

from .design import check_design, CONTROLLER_SPECS, DesignError, settings_from_values
from .law import SlidingModeLaw

__all__ = ['ControllerCore', 'CONTROLLER_NODE_SPECS', 'DESIGN_PARAMETERS']

_PLANT_MODES = next(spec for spec in PLANT_SPECS if spec.name == 'plant.modes')

#: Every parameter of the controller node: its own, the beam it is designed for, and the number
#: of plant modes its closed-loop check uses (the plant's ``plant.modes``).
CONTROLLER_NODE_SPECS = CONTROLLER_SPECS + BEAM_SPECS + (_PLANT_MODES,)

#: Names whose change needs a new design.
DESIGN_PARAMETERS = frozenset(spec.name for spec in CONTROLLER_NODE_SPECS)


class ControllerCore:
    """Design, validation and the control law for one controller.

    Parameters
    ----------
    values : dict
        Parameter name -> value for ``CONTROLLER_NODE_SPECS`` (missing ones default).

    Raises
    ------
    DesignError
        When the initial values do not give an acceptable design.
    """

    def __init__(self, values):
        full = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}
        full.update(values)
        self.values = full
        self._plant_models = {}
        self.design, self.analysis, self.warnings = self.validate(full)
        self.law = SlidingModeLaw(self.design)
        self.version = 1
        self._staged = None

    def _plant_model(self, values):
        key = (beam_from_values(values), values['plant.modes'])
        if key not in self._plant_models:
            self._plant_models[key] = ModalModel(*key)
        return self._plant_models[key]

    def validate(self, values):
        """Design for ``values`` and check it; return ``(design, analysis, warnings)``.

        Raises
        ------
        DesignError
            With the parameter, eigenvalue or condition that failed.
        """
        specs = {spec.name: spec for spec in CONTROLLER_NODE_SPECS}
        for name, value in values.items():
            if name in specs:
                try:
                    validate_value(specs[name], value)
                except ParameterError as error:
                    raise DesignError(str(error)) from None
        settings = settings_from_values(values)
        return check_design(beam_from_values(values), settings, self._plant_model(values))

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

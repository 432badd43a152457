"""The controller's parameter table and the typed settings generated from it (no rclpy).

Every controller parameter is declared once in :data:`CONTROLLER_TABLE` (name, type, default,
unit, range, read-only flag, description); :class:`ControllerSettings` is generated from it
(:func:`flexlink_msgs_py.params.typed_settings`), so the node, the scenario files, the
command-line tools and the cores read the same defaults and rules. The controller node also
declares the plant parameters its design and sampling depend on
(:data:`flexlink_plant.params.SHARED_SPECS`: ``beam.*``, ``plant.modes``, ``plant.step``).
"""

from flexlink_msgs_py.params import (
    ParameterError, ParamSpec, ParamTable, typed_settings, TypedSettings)
from flexlink_plant.params import (
    BEAM_SPECS, CONTROL_DELAY, CONTROL_PERIOD, MAX_MODES, PLANT_MODES, PLANT_STEP)

__all__ = ['CONTROLLER_TABLE', 'CONTROLLER_SPECS', 'CONTROLLER_NODE_SPECS', 'DESIGN_SPECS',
           'ControllerSettings', 'SWITCHABLE_PREFIXES', 'NO_EXPLICIT_POLES',
           'check_plant_modes']

CONTROLLER_TABLE = ParamTable((
    ParamSpec('impedance.mass', float, 0.06, 'Target impedance mass M [kg]', 'kg', 1e-6, 1e4),
    ParamSpec('impedance.damping', float, 2.1, 'Target impedance damping C [N s/m]', 'N s/m',
              0.0, 1e6),
    ParamSpec('impedance.stiffness', float, 16.0, 'Target impedance stiffness K [N/m]', 'N/m',
              0.0, 1e7),
    ParamSpec('impedance.bandwidth', float, 15.0,
              'Band (0, omega_0] where the impedance must hold, omega_0 [rad/s]', 'rad/s',
              1e-3, 1e5),
    ParamSpec('vibration.alpha', float, 50.0,
              'Vibration-pole factor alpha_v: poles -alpha_v zeta_i omega_i +/- j omega_i [-]',
              '', 1e-6, 1e6),
    ParamSpec('vibration.poles', list, [0.0],
              'Explicit vibration poles [rad/s]: flat list re_1, im_1, ..., re_n, im_n, one '
              'pair per design mode, conjugates implied (im = 0 gives a double real pole); '
              '[0.0] (or empty): use vibration.alpha', 'rad/s', -1e6, 1e6),
    ParamSpec('reaching.k', float, 0.2, 'Reaching-law switching gain k [m/s^2]', 'm/s^2', 0.0,
              1e6),
    ParamSpec('reaching.alpha', float, 1000.0, 'Reaching-law proportional gain alpha [1/s]',
              '1/s', 0.0, 1e7),
    ParamSpec('reaching.beta', float, 500.0, 'Reaching-law integral gain beta [1/s^2]',
              '1/s^2', 0.0, 1e9),
    ParamSpec('reaching.boundary_layer', float, 0.01,
              'Boundary layer phi of sat(s/phi) [m/s]; k/phi adds to alpha in the layer',
              'm/s', 1e-9, 1e3),
    ParamSpec('design.modes', int, 2,
              f'Flexible modes in the design model, 0 (rigid) to {MAX_MODES}', '', 0, MAX_MODES),
    CONTROL_PERIOD,
    CONTROL_DELAY,
    ParamSpec('validation.contact_stiffness', list, [100.0, 1000.0],
              'Wall stiffnesses k_e the sampled contact loop is checked against [N/m]', 'N/m',
              0.0, 1e7),
    ParamSpec('validation.strict', bool, True,
              'Refuse a design whose contact loop is unstable (else only warn)'),
    ParamSpec('collocated.bandwidth', float, 30.0,
              'Hub PD bandwidth omega_h of the collocated_pd law [rad/s]', 'rad/s', 1e-3, 1e4),
    ParamSpec('collocated.damping_ratio', float, 1.0,
              'Hub PD damping ratio zeta_h of the collocated_pd law [-]', '', 1e-3, 1e3),
    ParamSpec('controller.law', str, 'sliding_mode',
              "The control law: a built-in name ('sliding_mode', the paper's; "
              "'collocated_pd', the rigid-model baseline) or "
              'package.module:Class of a law importable from the environment '
              '(docs/writing-a-controller.md)', read_only=True),
))

#: The controller's own parameters.
CONTROLLER_SPECS = CONTROLLER_TABLE.specs
#: What ``flexlink design`` and ``flexlink sweep`` read: the controller's parameters and the
#: beam and plant modes of the model it is checked against.
DESIGN_SPECS = CONTROLLER_SPECS + BEAM_SPECS + (PLANT_MODES,)
#: Every parameter of the controller node: its own, the beam it is designed for, the plant
#: modes its closed-loop check uses and the plant step its control period is a multiple of.
CONTROLLER_NODE_SPECS = DESIGN_SPECS + (PLANT_STEP,)
#: ``vibration.poles`` value meaning "use vibration.alpha" (an array ROS can store).
NO_EXPLICIT_POLES = (0.0,)
#: Controller parameter families that a scenario's ``contact.gains`` may switch.
SWITCHABLE_PREFIXES = ('impedance.', 'vibration.', 'reaching.', 'collocated.')


@typed_settings(CONTROLLER_TABLE)
class ControllerSettings(TypedSettings):
    """Validated controller settings, generated from :data:`CONTROLLER_TABLE`.

    Each field is the parameter of the same name with dots as underscores
    (``impedance.mass`` -> ``impedance_mass``); units and rules are in the table.

    Attributes
    ----------
    impedance_mass, impedance_damping, impedance_stiffness : float
        Target impedance M [kg], C [N s/m], K [N/m].
    impedance_bandwidth : float
        omega_0 [rad/s].
    vibration_alpha : float
        alpha_v [-].
    vibration_poles : tuple of float
        Flat (re, im) pairs [rad/s]; ``(0.0,)`` or empty to use ``vibration_alpha`` (see
        :attr:`explicit_vibration_poles`).
    reaching_k, reaching_alpha, reaching_beta : float
        k [m/s^2], alpha [1/s], beta [1/s^2].
    reaching_boundary_layer : float
        phi [m/s].
    design_modes : int
        n_design.
    control_period : float
        T_c [s].
    control_delay_steps : int
        Control periods between the state a command is computed from and its application,
        0 or 1 (with 1 the law predicts the state one period ahead).
    validation_contact_stiffness : tuple of float
        Wall stiffnesses checked [N/m].
    validation_strict : bool
        Contact instability refuses the design when True.
    collocated_bandwidth, collocated_damping_ratio : float
        omega_h [rad/s], zeta_h [-] of the ``collocated_pd`` law.
    controller_law : str
        The control law (:func:`~flexlink_impedance_controller.control.law_interface.load_law`).
    """

    impedance_mass: float
    impedance_damping: float
    impedance_stiffness: float
    impedance_bandwidth: float
    vibration_alpha: float
    vibration_poles: tuple[float, ...]
    reaching_k: float
    reaching_alpha: float
    reaching_beta: float
    reaching_boundary_layer: float
    design_modes: int
    control_period: float
    control_delay_steps: int
    validation_contact_stiffness: tuple[float, ...]
    validation_strict: bool
    collocated_bandwidth: float
    collocated_damping_ratio: float
    controller_law: str

    @property
    def explicit_vibration_poles(self) -> tuple[float, ...]:
        """The explicit (re, im) list, or () when the alpha rule applies.

        ``[0.0]`` is the "no explicit poles" value: ROS cannot store an empty array whose
        type it knows (``ros2 param get``, ``dump`` and ``load`` all need a value), and a
        single number is never a list of pairs.
        """
        return () if self.vibration_poles in ((), NO_EXPLICIT_POLES) else self.vibration_poles

    def _check(self) -> None:
        poles, n_design = self.explicit_vibration_poles, self.design_modes
        if poles and len(poles) != 2 * n_design:
            raise ParameterError(
                f'vibration.poles = {list(poles)!r} refused: expected {2 * n_design} numbers '
                f'(one re, im pair per design mode, design.modes = {n_design}), found '
                f'{len(poles)}')


def check_plant_modes(n_plant: int, design_modes: int) -> None:
    """Refuse a plant with fewer modes than the design measures.

    Parameters
    ----------
    n_plant : int
        ``plant.modes`` of the plant the loop is closed with.
    design_modes : int
        ``design.modes`` of the controller.

    Raises
    ------
    ParameterError
        When ``n_plant < design_modes``.
    """
    if n_plant < design_modes:
        raise ParameterError(f'plant.modes = {n_plant} refused: must be >= design.modes '
                             f'= {design_modes}')

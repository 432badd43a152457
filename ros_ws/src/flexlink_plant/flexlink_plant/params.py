"""Parameter table of the plant, shared with the controller and the tools (no rclpy).

The names are the contract between the plant node, the controller node (which reads the
``beam.*`` parameters to build its design model), the scenario files and users' parameter
files (``config/flexlink.yaml``).
"""

from flexlink_msgs_py.params import ParamSpec

from .model import BeamParameters, MAX_MODES, ModalModel
from .plant import FlexiblePlant, WallParameters

__all__ = ['BEAM_SPECS', 'PLANT_SPECS', 'WALL_SPECS', 'beam_from_values', 'wall_from_values',
           'plant_from_values']

BEAM_SPECS = (
    ParamSpec('beam.length', float, 0.9, 'Link length l [m]', 'm', 0.0, None, low_open=True,
              read_only=True),
    ParamSpec('beam.youngs_modulus', float, 2.06e11, "Young's modulus E [Pa]", 'Pa', 0.0, None,
              low_open=True, read_only=True),
    ParamSpec('beam.area_moment', float, 1.41e-11, 'Second moment of area I [m^4]', 'm^4',
              0.0, None, low_open=True, read_only=True),
    ParamSpec('beam.mass_per_length', float, 0.405, 'Mass per unit length rho [kg/m]', 'kg/m',
              0.0, None, low_open=True, read_only=True),
    ParamSpec('beam.tip_mass', float, 0.66, 'Tip point mass M_t [kg]', 'kg', 0.0, None,
              read_only=True),
    ParamSpec('beam.hub_inertia', float, 0.2, 'Hub inertia J [kg m^2]', 'kg m^2', 0.0, None,
              read_only=True),
    ParamSpec('beam.damping', float, 1.2e-4,
              'Kelvin-Voigt damping delta [s]; zeta_i = delta omega_i / 2', 's', 0.0, 1.0,
              read_only=True),
)

WALL_SPECS = (
    ParamSpec('wall.position', float, 0.16, 'Wall surface x_wall along the tip coordinate [m]',
              'm', -10.0, 10.0),
    ParamSpec('wall.stiffness', float, 100.0, 'Wall spring stiffness k_e [N/m]', 'N/m', 0.0,
              1e7),
    ParamSpec('wall.damping', float, 0.0, 'Wall damper c_e [N s/m]; force never negative',
              'N s/m', 0.0, 1e5),
    ParamSpec('wall.enabled', bool, True, 'Whether the wall exists'),
)

PLANT_SPECS = BEAM_SPECS + (
    ParamSpec('plant.modes', int, 4, f'Flexible modes simulated, 0 (rigid) to {MAX_MODES}', '',
              0, MAX_MODES, read_only=True),
    ParamSpec('plant.step', float, 0.001,
              'Integration and publication step [s]; an integer number of nanoseconds', 's',
              1e-6, 0.1, read_only=True),
    ParamSpec('plant.clock', str, 'lockstep',
              'lockstep: step when the command for the step arrives; realtime: wall timer',
              choices=('lockstep', 'realtime'), read_only=True),
    ParamSpec('plant.duration', float, 0.0,
              'Stop stepping after this simulated time [s]; 0 runs until stopped', 's', 0.0,
              1e6),
) + WALL_SPECS + (
    ParamSpec('initial.tip_position', float, 0.08,
              'Tip position at start and after reset, link undeformed and at rest [m]', 'm',
              -10.0, 10.0),
    ParamSpec('command.max_abs', float, 1e4,
              'Commands with |u| above this are refused and the last valid one held '
              '[rad/s^2]', 'rad/s^2', 0.0, None, low_open=True),
    ParamSpec('state.max_abs', float, 1e3,
              'The plant stops when |theta|, |x| or a modal coordinate exceeds this', '', 0.0,
              None, low_open=True),
    ParamSpec('lockstep.start_delay', float, 0.5,
              'Wall time between discovering a command publisher and publishing the first '
              'state, so that every subscriber is matched [s]', 's', 0.0, 60.0),
    ParamSpec('lockstep.resend_period', float, 0.5,
              'Wall time without a command after which the current state is sent again [s]',
              's', 0.01, 60.0),
    ParamSpec('lockstep.warn_timeout', float, 2.0,
              'Wall time without a command after which a warning is logged once [s]', 's',
              0.01, 3600.0),
    ParamSpec('realtime.fallback', str, 'hold',
              'realtime mode, command late: hold the last command or apply zero acceleration',
              choices=('hold', 'zero')),
    ParamSpec('sync.recorder_window', int, 0,
              'Lockstep flow control: do not run more than this many steps ahead of the bag '
              'recorder (0 = do not wait for a recorder)', 'steps', 0, 1000),
    ParamSpec('marker.period', float, 0.02,
              'Simulated time between beam_marker messages [s]; 0 disables them', 's', 0.0,
              10.0),
)


def beam_from_values(values):
    """Build :class:`BeamParameters` from a dict holding the ``beam.*`` parameters."""
    return BeamParameters(**{spec.name.split('.', 1)[1]: values[spec.name]
                             for spec in BEAM_SPECS})


def wall_from_values(values):
    """Build :class:`WallParameters` from a dict holding the ``wall.*`` parameters."""
    return WallParameters(position=values['wall.position'], stiffness=values['wall.stiffness'],
                          damping=values['wall.damping'], enabled=values['wall.enabled'])


def plant_from_values(values):
    """The plant a node or a batch run simulates for these parameter values.

    Returns
    -------
    FlexiblePlant
        ``plant.modes`` modes of the ``beam.*`` link, the ``wall.*`` wall, stepped at
        ``plant.step``, bounded by ``state.max_abs``, reset to ``initial.tip_position``.
    """
    model = ModalModel(beam_from_values(values), values['plant.modes'])
    plant = FlexiblePlant(model, wall_from_values(values), values['plant.step'],
                          values['state.max_abs'])
    plant.reset(values['initial.tip_position'])
    return plant

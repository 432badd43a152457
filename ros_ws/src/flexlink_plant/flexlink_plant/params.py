"""Parameter tables of the plant, shared with the controller and the tools (no rclpy).

Every plant-side parameter is declared here once: name, type, default, unit, range,
read-only flag and description. The typed settings that the cores use are generated from
these tables (:func:`flexlink_msgs_py.params.typed_settings`): ``BeamParameters``
(:mod:`.model`) from :data:`BEAM_TABLE`, ``WallParameters`` (:mod:`.plant`) from
:data:`WALL_TABLE` and :class:`PlantSettings` from :data:`PLANT_OWN_TABLE`. The names are the
contract between the plant node, the controller node (which reads ``beam.*``,
``plant.modes``, ``plant.step`` and ``control.period`` for its design and its sampling), the
scenario files and users' parameter files (``config/flexlink.yaml``).
"""

from enum import Enum

from flexlink_msgs_py.params import ParamSpec, ParamTable, typed_settings, TypedSettings

__all__ = ['MAX_MODES', 'BEAM_TABLE', 'WALL_TABLE', 'PLANT_OWN_TABLE', 'BEAM_SPECS',
           'WALL_SPECS', 'PLANT_SPECS', 'SHARED_SPECS', 'SIMULATED_PLANT_SPECS', 'CONTROL_PERIOD',
           'CONTROL_DELAY',
           'PlantSettings',
           'Clock', 'RealtimeFallback']

#: Largest number of flexible modes a model may keep.
MAX_MODES = 10


class Clock(str, Enum):
    """Values of ``plant.clock``."""

    LOCKSTEP = 'lockstep'
    REALTIME = 'realtime'


class RealtimeFallback(str, Enum):
    """Values of ``realtime.fallback``."""

    HOLD = 'hold'
    ZERO = 'zero'


BEAM_TABLE = ParamTable((
    ParamSpec('beam.length', float, 0.9, 'Link length l [m]', 'm', 1e-3, 100.0,
              read_only=True),
    ParamSpec('beam.youngs_modulus', float, 2.06e11, "Young's modulus E [Pa]", 'Pa', 1e3,
              1e13, read_only=True),
    ParamSpec('beam.area_moment', float, 1.41e-11, 'Second moment of area I [m^4]', 'm^4',
              1e-20, 1.0, read_only=True),
    ParamSpec('beam.mass_per_length', float, 0.405, 'Mass per unit length rho [kg/m]', 'kg/m',
              1e-6, 1e4, read_only=True),
    ParamSpec('beam.tip_mass', float, 0.66, 'Tip point mass M_t [kg]', 'kg', 0.0, 1e4,
              read_only=True),
    ParamSpec('beam.hub_inertia', float, 0.2, 'Hub inertia J [kg m^2]', 'kg m^2', 0.0, 1e4,
              read_only=True),
    ParamSpec('beam.damping', float, 1.2e-4,
              'Kelvin-Voigt damping delta [s]; zeta_i = delta omega_i / 2', 's', 0.0, 1.0,
              read_only=True),
), prefix='beam.')

WALL_TABLE = ParamTable((
    ParamSpec('wall.position', float, 0.16, 'Wall surface x_wall along the tip coordinate [m]',
              'm', -10.0, 10.0),
    ParamSpec('wall.stiffness', float, 100.0, 'Wall spring stiffness k_e [N/m]', 'N/m', 0.0,
              1e7),
    ParamSpec('wall.damping', float, 0.0, 'Wall damper c_e [N s/m]; force never negative',
              'N s/m', 0.0, 1e5),
    ParamSpec('wall.enabled', bool, True, 'Whether the wall exists'),
), prefix='wall.')

#: The controller's sampling period: a plant parameter too, because the plant holds the
#: command between control instants and, in lockstep, waits for a command only at them.
CONTROL_PERIOD = ParamSpec(
    'control.period', float, 0.001,
    'Control period T_c [s]: the controller computes a command at every whole multiple of '
    'it and the plant holds the command in between; a whole multiple of plant.step', 's',
    1e-6, 1.0, read_only=True)

#: The command's transport delay in control periods, a plant parameter too: with 1 the plant
#: applies at control instant k the command computed from the state of instant k - 1.
CONTROL_DELAY = ParamSpec(
    'control.delay_steps', int, 0,
    'Control periods between the state a command is computed from and the instant it is '
    'applied: 0, the command of state k is applied at k (the plant waits for it in '
    'lockstep); 1, at k + 1, and the controller predicts the state of k + 1 with its '
    'design model (for realtime clocks whose round trip does not fit in a period)',
    'periods', 0, 1, read_only=True)

PLANT_MODES = ParamSpec('plant.modes', int, 4,
                        f'Flexible modes simulated, 0 (rigid) to {MAX_MODES}', '', 0,
                        MAX_MODES, read_only=True)
PLANT_STEP = ParamSpec('plant.step', float, 0.001,
                       'Integration and publication step [s]; an integer number of '
                       'nanoseconds', 's', 1e-6, 0.1, read_only=True)

PLANT_OWN_TABLE = ParamTable((
    PLANT_MODES,
    PLANT_STEP,
    ParamSpec('plant.clock', str, Clock.LOCKSTEP.value,
              'lockstep: step when the command for the step arrives; realtime: wall timer',
              choices=tuple(c.value for c in Clock), read_only=True),
    ParamSpec('plant.duration', float, 0.0,
              'Stop stepping after this simulated time [s]; 0 runs until stopped', 's', 0.0,
              1e6),
    CONTROL_PERIOD,
    CONTROL_DELAY,
    ParamSpec('initial.tip_position', float, 0.08,
              'Tip position at start and after reset, link undeformed and at rest [m]', 'm',
              -10.0, 10.0),
    ParamSpec('command.max_abs', float, 1e4,
              'Commands with |u| above this are refused and the last valid one held '
              '[rad/s^2]', 'rad/s^2', 0.0, 1e12, low_open=True),
    ParamSpec('state.max_abs', float, 1e3,
              'The plant stops when |theta|, |x| or a modal coordinate exceeds this', '', 0.0,
              1e12, low_open=True),
    ParamSpec('lockstep.start_delay', float, 0.5,
              'Wall time between discovering a command publisher and publishing the first '
              'state, so that every subscriber is matched [s]', 's', 0.0, 60.0),
    ParamSpec('lockstep.resend_period', float, 0.5,
              'Wall time without a command after which the current state is sent again [s]',
              's', 0.01, 60.0),
    ParamSpec('lockstep.warn_timeout', float, 2.0,
              'Wall time without a command after which a warning is logged once [s]', 's',
              0.01, 3600.0),
    ParamSpec('realtime.fallback', str, RealtimeFallback.HOLD.value,
              'realtime mode, command late: hold the last command or apply zero acceleration',
              choices=tuple(f.value for f in RealtimeFallback)),
    ParamSpec('sync.recorder_window', int, 0,
              'Lockstep flow control: do not run more than this many steps ahead of the bag '
              'recorder (0 = do not wait for a recorder)', 'steps', 0, 1000),
    ParamSpec('marker.period', float, 0.02,
              'Simulated time between beam_marker messages [s]; 0 disables them', 's', 0.0,
              10.0),
))

BEAM_SPECS = BEAM_TABLE.specs
WALL_SPECS = WALL_TABLE.specs
#: Every parameter of the plant node, in the order of its declaration.
PLANT_SPECS = BEAM_SPECS + PLANT_OWN_TABLE.specs[:4] + WALL_SPECS + PLANT_OWN_TABLE.specs[4:]
#: Plant parameters the controller declares too (its design model and its sampling).
SHARED_SPECS = BEAM_SPECS + (PLANT_MODES, PLANT_STEP, CONTROL_PERIOD, CONTROL_DELAY)
#: What a scenario's ``simulated_plant`` (and ``--plant-set``) may change: the simulated link
#: only; the controller keeps designing on the nominal values.
SIMULATED_PLANT_SPECS = BEAM_SPECS + (PLANT_MODES,)


@typed_settings(PLANT_OWN_TABLE)
class PlantSettings(TypedSettings):
    """The plant node's own settings (beam and wall apart); see :data:`PLANT_OWN_TABLE`.

    Attributes
    ----------
    plant_modes : int
    plant_step : float
        [s]
    plant_clock : str
        One of :class:`Clock`.
    plant_duration : float
        [s], 0 = run until stopped.
    control_period : float
        [s], a whole multiple of ``plant_step``.
    control_delay_steps : int
        [control periods], 0 or 1.
    initial_tip_position : float
        [m]
    command_max_abs : float
        [rad/s^2]
    state_max_abs : float
    lockstep_start_delay, lockstep_resend_period, lockstep_warn_timeout : float
        [s] of wall time.
    realtime_fallback : str
        One of :class:`RealtimeFallback`.
    sync_recorder_window : int
        [steps]
    marker_period : float
        [s]
    """

    plant_modes: int
    plant_step: float
    plant_clock: str
    plant_duration: float
    control_period: float
    control_delay_steps: int
    initial_tip_position: float
    command_max_abs: float
    state_max_abs: float
    lockstep_start_delay: float
    lockstep_resend_period: float
    lockstep_warn_timeout: float
    realtime_fallback: str
    sync_recorder_window: int
    marker_period: float

    def _check(self):
        from flexlink_msgs_py.lockstep import SamplingGrid
        SamplingGrid.from_seconds(self.plant_step, self.control_period)

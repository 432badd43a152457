"""The time series of one run and the scenario context recorded with it (no rclpy).

A :class:`RunData` holds a run on the plant step grid, from a bag (:mod:`.bag_data`) or from the
batch engines; :func:`run_scenario`, :func:`contact_setup` and :func:`run_setup` read its
metadata (the run's effective scenario).
"""

from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING

import numpy as np

from flexlink_impedance_controller.runs.units import UNITS

if TYPE_CHECKING:
    from flexlink_impedance_controller.scenario.schema import Scenario

__all__ = ['RunData', 'ContactSetup', 'contact_setup', 'run_scenario', 'RunSetup', 'run_setup',
           'SERIES', 'run_columns']

#: Time series of a :class:`RunData`, in CSV column order (``q``, ``q_dot`` follow).
SERIES = ('t', 'theta', 'theta_dot', 'tau', 'x', 'x_dot', 'force', 'u', 'x_d', 's', 'eta',
          'impedance_error')
_OPTIONAL = ('tau', 'u', 'x_d', 's', 'eta', 'impedance_error')


@dataclass
class RunData:
    """Time series of one run on the plant step grid.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Simulated time [s], strictly increasing.
    theta, theta_dot, tau : ndarray, shape (N,)
        Hub angle [rad], velocity [rad/s], torque [N m] (NaN if not recorded).
    q, q_dot : ndarray, shape (N, n_modes)
        Modal coordinates [m kg^0.5] and velocities [m kg^0.5/s] of the plant's
        mass-normalised modes.
    x, x_dot : ndarray, shape (N,)
        Tip position [m] and velocity [m/s].
    force : ndarray, shape (N,)
        Contact force f >= 0 [N].
    u : ndarray, shape (N,)
        Command answering each state [rad/s^2]; NaN where none.
    x_d : ndarray, shape (N,)
        Desired tip position [m]; NaN where unknown.
    s, eta, impedance_error : ndarray, shape (N,)
        From ``controller_state``: sliding variable, impedance integral [N s], impedance
        error [N]; NaN if missing.
    events : list of dict
        Scenario events, each with ``time_s``, ``what``, ``accepted``, ``reason``.
    metadata : dict
        Run metadata; ``metadata['scenario']`` is the scenario mapping (as parsed from its
        YAML file) or a :class:`~flexlink_impedance_controller.scenario.schema.Scenario`.
    """

    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    x: np.ndarray
    x_dot: np.ndarray
    force: np.ndarray
    # The optional series: None is accepted and __post_init__ replaces it with NaN, so the
    # attribute is always an array (what a dataclass field's type cannot say).
    tau: np.ndarray = None  # type: ignore[assignment]
    u: np.ndarray = None  # type: ignore[assignment]
    x_d: np.ndarray = None  # type: ignore[assignment]
    s: np.ndarray = None  # type: ignore[assignment]
    eta: np.ndarray = None  # type: ignore[assignment]
    impedance_error: np.ndarray = None  # type: ignore[assignment]
    events: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f'RunData.t must be 1-D with at least 2 samples, found shape '
                             f'{t.shape}')
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError('RunData.t must be finite and strictly increasing')
        n = t.size
        self.t = t
        for name in SERIES[1:]:
            value = getattr(self, name)
            if value is None and name in _OPTIONAL:
                value = np.full(n, np.nan)
            value = np.asarray(value, dtype=float)
            if value.shape != (n,):
                raise ValueError(f'RunData.{name} must have shape ({n},), found {value.shape}')
            setattr(self, name, value)
        for name in ('q', 'q_dot'):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim == 1 and value.size == n:
                value = value.reshape(n, 1)
            if value.ndim != 2 or value.shape[0] != n:
                raise ValueError(f'RunData.{name} must have shape ({n}, n_modes), found '
                                 f'{value.shape}')
            setattr(self, name, value)
        if self.q.shape != self.q_dot.shape:
            raise ValueError(f'RunData.q and q_dot shapes differ: {self.q.shape} and '
                             f'{self.q_dot.shape}')
        if not isinstance(self.events, list):
            raise TypeError(f'RunData.events must be a list, found {type(self.events).__name__}')
        if not isinstance(self.metadata, dict):
            raise TypeError(f'RunData.metadata must be a dict, found '
                            f'{type(self.metadata).__name__}')

    @property
    def n_modes(self) -> int:
        """Number of plant modes recorded."""
        return self.q.shape[1]

    def series(self, name: str) -> np.ndarray:
        """A quantity by name: a field, or ``q_i`` / ``q_dot_i`` (1-based mode index)."""
        for prefix, array in (('q_dot_', self.q_dot), ('q_', self.q)):
            if name.startswith(prefix) and name[len(prefix):].isdigit():
                index = int(name[len(prefix):]) - 1
                if not 0 <= index < array.shape[1]:
                    raise KeyError(f'{name}: run has {array.shape[1]} modes')
                return array[:, index]
        if name in SERIES:
            return getattr(self, name)
        raise KeyError(f'unknown quantity {name!r}')


@dataclass(frozen=True)
class ContactSetup:
    """What the steady-state prediction needs.

    Attributes
    ----------
    wall_position_m, wall_stiffness_n_per_m : float
        x_wall [m], k_e [N/m] (NaN when unknown).
    contact_stiffness_n_per_m : float
        Contact-phase impedance.stiffness K [N/m] (NaN when unknown).
    contact_mass_kg, contact_damping_n_s_per_m : float
        Contact-phase M [kg] and C [N s/m] (NaN when unknown).
    desired_position_m : float
        Contact-phase x_d [m] (NaN when unknown).
    name : str
        Scenario name ('' when unknown).
    """

    wall_position_m: float = math.nan
    wall_stiffness_n_per_m: float = math.nan
    contact_stiffness_n_per_m: float = math.nan
    contact_mass_kg: float = math.nan
    contact_damping_n_s_per_m: float = math.nan
    desired_position_m: float = math.nan
    name: str = ''


def run_scenario(run: RunData) -> 'Scenario | None':
    """The run's scenario as a ``Scenario`` (None when the metadata has none).

    ``metadata['scenario']`` may be a ``Scenario``, a scenario mapping (validated with the
    scenario schema) or YAML text.
    """
    from flexlink_impedance_controller.scenario.schema import Scenario, scenario_from_dict
    import yaml

    scenario = run.metadata.get('scenario')
    if isinstance(scenario, str):
        scenario = yaml.safe_load(scenario)
    if isinstance(scenario, dict):
        bag = run.metadata.get('bag')
        source = f'{bag}/metadata.yaml: custom_data scenario_yaml' if bag else \
            'metadata.scenario'
        scenario = scenario_from_dict(scenario, source=source)
    return scenario if isinstance(scenario, Scenario) else None


def contact_setup(run: RunData) -> ContactSetup:
    """Read the contact setup from ``run.metadata``.

    The scenario comes from :func:`run_scenario`; keys ``wall.position``, ``wall.stiffness``,
    ``contact.impedance.stiffness``, ``contact.impedance.mass``, ``contact.impedance.damping``
    and ``contact.desired_position_m`` directly in ``metadata`` override it.
    """
    values: dict = {}
    scenario = run_scenario(run)
    if scenario is not None:
        values['name'] = scenario.name
        values['wall_position_m'] = scenario.wall_position_m
        values['wall_stiffness_n_per_m'] = scenario.wall_stiffness_n_per_m
        values['contact_stiffness_n_per_m'] = scenario.contact_value('impedance.stiffness',
                                                                     math.nan)
        values['contact_mass_kg'] = scenario.contact_value('impedance.mass', math.nan)
        values['contact_damping_n_s_per_m'] = scenario.contact_value('impedance.damping',
                                                                     math.nan)
        if scenario.contact_desired is not None:
            values['desired_position_m'] = scenario.contact_desired.position_m
    overrides = {'wall.position': 'wall_position_m', 'wall.stiffness': 'wall_stiffness_n_per_m',
                 'contact.impedance.stiffness': 'contact_stiffness_n_per_m',
                 'contact.impedance.mass': 'contact_mass_kg',
                 'contact.impedance.damping': 'contact_damping_n_s_per_m',
                 'contact.desired_position_m': 'desired_position_m'}
    for key, name in overrides.items():
        if run.metadata.get(key) is not None:
            values[name] = float(run.metadata[key])
    return ContactSetup(**values)


def run_columns(run: RunData) -> dict:
    """The run's time series as a column dict for :func:`.report.write_csv`: headers with
    their unit (``t [s]``, ``x [m]``; ``q [m kg^0.5]`` becomes ``q_1 [m kg^0.5]``, ...; the
    modal coordinates of the mass-normalised modes are in m kg^0.5)."""
    columns = {f'{name} [{UNITS[name]}]': getattr(run, name) for name in SERIES}
    columns[f'q [{UNITS["q"]}]'] = run.q
    columns[f'q_dot [{UNITS["q_dot"]}]'] = run.q_dot
    return columns


@dataclass(frozen=True)
class RunSetup:
    """What a run was: its effective scenario's parameters, phase by phase.

    Attributes
    ----------
    scenario : str
        The scenario's name.
    duration_s : float
        Simulated duration asked for [s].
    plant : dict
        The plant's values (every plant parameter; the simulated plant's, ``--plant-set``
        included).
    free, contact : dict
        The controller's values in free motion and after the switch (None without a contact
        section).
    free_poles, contact_poles : list of complex
        The sliding poles each gain set asks for: the 2 impedance roots, then one pair per
        design mode (the rule -alpha_v zeta_i omega_i +/- j omega_i or ``vibration.poles``)
        [rad/s].
    free_desired, contact_desired : str
        x_d of each phase in words.
    detection : str
        How contact is detected, in words ('' without a contact section).
    pinned : dict
        ``--set`` values (the effective scenario's ``pinned``).
    simulated_plant : dict
        ``--plant-set`` values (the effective scenario's ``simulated_plant``).
    """

    scenario: str
    duration_s: float
    plant: dict
    free: dict
    contact: dict | None
    free_poles: list
    contact_poles: list | None
    free_desired: str
    contact_desired: str
    detection: str
    pinned: dict
    simulated_plant: dict

    def explicit_poles(self, phase: str) -> bool:
        """Whether the gain set of ``phase`` gives ``vibration.poles`` (not the alpha rule)."""
        from flexlink_impedance_controller.design.settings import NO_EXPLICIT_POLES
        values = self.free if phase == 'free' else self.contact
        assert values is not None  # asked only of a phase the run has
        poles = tuple(values.get('vibration.poles') or ())
        return poles not in ((), NO_EXPLICIT_POLES)

    def as_dict(self) -> dict:
        """JSON-ready (``summary.json``'s ``setup``): poles as ``[re, im]`` pairs."""
        def poles(values):
            return None if values is None else [[p.real, p.imag] for p in values]
        return {'scenario': self.scenario, 'duration_s': self.duration_s,
                'plant': dict(self.plant), 'free': dict(self.free),
                'contact': None if self.contact is None else dict(self.contact),
                'free_poles': poles(self.free_poles), 'contact_poles': poles(self.contact_poles),
                'free_desired': self.free_desired, 'contact_desired': self.contact_desired,
                'detection': self.detection, 'pinned': dict(self.pinned),
                'simulated_plant': dict(self.simulated_plant)}


def _sliding_poles(values):
    """The sliding poles a controller's values ask for [rad/s]."""
    from flexlink_plant.model import BeamParameters, modal_model
    from flexlink_impedance_controller.design.settings import ControllerSettings
    from flexlink_impedance_controller.design.surface import requested_sliding_poles

    settings = ControllerSettings.from_values(values)
    model = modal_model(BeamParameters.from_values(values), settings.design_modes)
    return [complex(p) for p in requested_sliding_poles(model, settings)]


def _trajectory_text(trajectory):
    if trajectory is None:
        return ''
    if trajectory.kind == 'ramp':
        return f'ramp x_d = {trajectory.start_m:g} + {trajectory.rate_m_per_s:g} t [m]'
    return f'constant x_d = {trajectory.position_m:g} m'


def run_setup(run: RunData) -> 'RunSetup | None':
    """The run's set-up from its effective scenario (:class:`RunSetup`), or None.

    The values are those both engines start from: the effective scenario through the one
    parameter route (:func:`~.parameters.resolve_run`, without the design check), so a bag and
    its batch run give the same set-up. None when the metadata holds no scenario or one that
    does not resolve.
    """
    from flexlink_impedance_controller.runs.parameters import resolve_run

    try:
        scenario = run_scenario(run)
        if scenario is None:
            return None
        parameters = resolve_run(scenario, check_design=False, with_text=False)
        free = dict(parameters.controller)
        contact = None
        if scenario.contact_detection is not None:
            contact = dict(free, **scenario.contact_gains)
        free_poles = _sliding_poles(free)
        contact_poles = _sliding_poles(contact) if contact is not None else None
    except (ValueError, TypeError, KeyError, ArithmeticError):
        return None
    detection = scenario.contact_detection
    contact_desired = _trajectory_text(scenario.contact_desired)
    if scenario.contact_offset_from_wall_m is not None:
        contact_desired += (f' (wall + {scenario.contact_offset_from_wall_m:g} m)')
    return RunSetup(
        scenario=scenario.name, duration_s=float(scenario.duration_s),
        plant=dict(parameters.plant), free=free, contact=contact, free_poles=free_poles,
        contact_poles=contact_poles, free_desired=_trajectory_text(scenario.free_desired),
        contact_desired=contact_desired,
        detection='' if detection is None else (
            f'f > {detection.force_threshold_n:g} N for {detection.debounce_steps} '
            'consecutive plant steps'),
        pinned=dict(scenario.pinned), simulated_plant=dict(scenario.simulated_plant))

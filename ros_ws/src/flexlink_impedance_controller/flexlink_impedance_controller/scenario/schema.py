"""Scenario files: schema, loader and the free/contact schedule (no rclpy).

A scenario says how one experiment of the paper is run: the plant parameters that differ from
the defaults, the controller gains and desired tip trajectory of the free phase, how contact
is detected, and the gains and desired tip position switched in at contact. The ROS scenario
node and the ROS-free batch engine both drive a run through :class:`ScenarioSchedule`, so
both switch at the identical plant step.

Schema
------
A scenario file is a YAML mapping (see also ``docs/scenarios.md``)::

    name: case_a                  # str, required, not empty
    description: ...              # str, optional ('')
    duration: 5.0                 # simulated time [s], float > 0, optional (5.0)
    plant:                        # optional plant parameter overrides (flexlink_plant
      wall.position: 0.16         #   PLANT_SPECS names; dotted or nested keys), each
      wall.stiffness: 100.0       #   value checked by the parameter's own rule
      wall.damping: 0.0
      wall.enabled: true
      initial.tip_position: 0.08
    free:                         # required
      gains:                      # optional: any controller parameter (CONTROLLER_SPECS),
                                  #   and the own parameters of the law controller.law
                                  #   names here or in pinned (law_params)
        impedance.mass: 0.06
        impedance.damping: 2.1
        impedance.stiffness: 16.0
        impedance.bandwidth: 15.0
        vibration.alpha: 50.0
        reaching.k: 0.2
        reaching.alpha: 1000.0
        reaching.beta: 500.0
      desired:                    # required
        kind: ramp                # x_d = start + rate t   (start [m], rate [m/s])
        start: 0.08
        rate: 0.05
        # or: {kind: constant, position: 0.1}   x_d = position [m]
    contact:                      # optional; without it the run never switches
      detect:                     # required
        force_threshold: 0.05     # [N], float > 0
        debounce_steps: 3         # consecutive plant steps with f > threshold, int >= 1
      gains:                      # optional: impedance.*, vibration.*, reaching.*,
                                  #   collocated.* and the law's own live parameters only
        impedance.mass: 0.06
        impedance.damping: 1.8
        impedance.stiffness: 12.5
      desired:                    # required; constant only, zero velocity and acceleration
        kind: constant
        offset_from_wall: 0.02    # x_d = wall.position + offset [m], offset > 0
        # or: position: 0.18      # x_d [m], must lie behind the wall (> wall.position)

Unknown keys, wrong types, missing or empty values and impossible numbers are refused with a
:class:`ScenarioError` naming the file, the dotted key and the rule.

Parameter names and rules come from the parameter tables
(:data:`flexlink_plant.params.PLANT_SPECS`,
:data:`flexlink_impedance_controller.design.settings.CONTROLLER_TABLE`): a value in a scenario is
judged by the same rule as on the command line and on a running node.

``simulated_plant`` (optional): ``beam.*`` and ``plant.modes`` of the simulated plant where it
differs from the model the controller designs on (its ``plant`` values); ``--plant-set`` writes
here.

``pinned`` (optional) is what ``flexlink run`` and ``flexlink batch`` write for ``--set``
overrides in the effective scenario of a run: a mapping of plant or controller parameters that
hold for the whole run. A pinned value replaces the file's value in ``plant`` and
``free.gains``, and a contact switch that names a pinned parameter leaves it as pinned (the
``contact_gains`` event says so).
"""

from dataclasses import dataclass, field
from enum import Enum
import math
from pathlib import Path
import re
from typing import Any

from flexlink_msgs_py.errors import InputError
from flexlink_msgs_py.params import flatten_parameters, ParameterError, validate_value
from flexlink_msgs_py.yamlfile import read_yaml
from flexlink_plant.params import PLANT_SPECS, SIMULATED_PLANT_SPECS

from flexlink_impedance_controller.design.settings import CONTROLLER_SPECS, SWITCHABLE_PREFIXES

__all__ = ['ScenarioError', 'TrajectoryKind', 'DesiredTrajectory', 'ContactDetection', 'Scenario',
           'load_scenario', 'scenario_from_dict',
           'SWITCHABLE_PREFIXES', 'DEFAULT_DURATION_S', 'MAX_DURATION_S', 'POSITION_RANGE_M',
           'RATE_RANGE_M_PER_S', 'MAX_FORCE_THRESHOLD_N', 'MAX_DEBOUNCE_STEPS']

#: Default run length [s].
DEFAULT_DURATION_S = 5.0
#: Longest run a scenario may ask for [s] (the plant's ``plant.duration`` range).
MAX_DURATION_S = next(spec.high for spec in PLANT_SPECS if spec.name == 'plant.duration')
_WALL = next(spec for spec in PLANT_SPECS if spec.name == 'wall.position')
#: Range of every position of a scenario [m] (x_d's start and position, the contact
#: position): the wall's and the initial tip position's.
POSITION_RANGE_M = (_WALL.low, _WALL.high)
#: Range of a ramp's rate [m/s]: over the longest run x_d stays a finite, representable
#: position.
RATE_RANGE_M_PER_S = (-10.0, 10.0)
#: Largest contact force threshold [N].
MAX_FORCE_THRESHOLD_N = 1e6
#: Most debounce steps: a run holds at most this many plant steps (runparams.MAX_RUN_STEPS).
MAX_DEBOUNCE_STEPS = 1_000_000


class ScenarioError(InputError):
    """A scenario file or mapping breaks the schema; the message names file, key and rule."""

    #: The message starts with the file: a node reports it as it is.
    names_its_file = True


class TrajectoryKind(str, Enum):
    """Values of a phase's ``desired.kind``."""

    #: x_d = start + rate t.
    RAMP = 'ramp'
    #: x_d = position.
    CONSTANT = 'constant'


@dataclass(frozen=True)
class DesiredTrajectory:
    """Desired tip trajectory of one phase.

    Attributes
    ----------
    kind : TrajectoryKind
        :attr:`~TrajectoryKind.RAMP` (x_d = start + rate t) or
        :attr:`~TrajectoryKind.CONSTANT` (x_d = position); given as the member or its text.
    start_m : float
        Ramp value at t = 0 [m] (ramp only).
    rate_m_per_s : float
        Ramp slope [m/s] (ramp only; 0 for constant).
    position_m : float
        Constant position [m] (constant only; for the contact phase already resolved from
        ``offset_from_wall``).
    """

    kind: str
    start_m: float = 0.0
    rate_m_per_s: float = 0.0
    position_m: float = 0.0

    def __post_init__(self):
        try:
            object.__setattr__(self, 'kind', TrajectoryKind(self.kind))
        except ValueError:
            raise ValueError(f'kind must be one of {", ".join(k.value for k in TrajectoryKind)}'
                             f', found {self.kind!r}') from None

    def evaluate(self, t_s: float) -> tuple[float, float, float]:
        """Return ``(x_d [m], x_d_dot [m/s], x_d_ddot [m/s^2])`` at time ``t_s`` [s]."""
        if self.kind == TrajectoryKind.RAMP:
            return self.start_m + self.rate_m_per_s * t_s, self.rate_m_per_s, 0.0
        return self.position_m, 0.0, 0.0


@dataclass(frozen=True)
class ContactDetection:
    """Contact detection rule.

    Attributes
    ----------
    force_threshold_n : float
        Contact force above which a step counts as in contact [N].
    debounce_steps : int
        Consecutive plant steps above the threshold needed to switch.
    """

    force_threshold_n: float
    debounce_steps: int


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    name, description : str
    duration_s : float
        Simulated run length [s].
    plant_params : dict
        Plant parameter overrides (dotted name -> validated value).
    free_gains : dict
        Controller parameters applied at start.
    free_desired : DesiredTrajectory
    contact_detection : ContactDetection or None
        None when the scenario has no ``contact`` section (never switches).
    contact_gains : dict
        Controller parameters switched at contact.
    contact_desired : DesiredTrajectory or None
        Constant desired position after contact (resolved against the wall position).
    contact_offset_from_wall_m : float or None
        The ``offset_from_wall`` as written, None when ``position`` was given.
    pinned : dict
        Parameters pinned for the whole run (``--set``), already applied to
        ``plant_params`` and ``free_gains``.
    contact_pinned : dict
        Contact gains of the file left out because they are pinned: name -> the file's value.
    simulated_plant : dict
        ``beam.*`` and ``plant.modes`` of the simulated plant where it differs from the model
        the controller designs on (``plant_params``; ``--plant-set`` writes here).
    source : str
        File name (or a label for mappings).
    raw_text : str
        The YAML text as read (for bag metadata); '' for mappings.
    document : dict
        The parsed YAML mapping.
    """

    name: str
    description: str
    duration_s: float
    plant_params: dict
    free_gains: dict
    free_desired: DesiredTrajectory
    contact_detection: ContactDetection | None = None
    contact_gains: dict = field(default_factory=dict)
    contact_desired: DesiredTrajectory | None = None
    contact_offset_from_wall_m: float | None = None
    pinned: dict = field(default_factory=dict)
    contact_pinned: dict = field(default_factory=dict)
    simulated_plant: dict = field(default_factory=dict)
    source: str = '<mapping>'
    raw_text: str = ''
    document: dict = field(default_factory=dict)

    def plant_value(self, name: str) -> Any:
        """A plant parameter: the scenario's override, else the plant default."""
        if name in self.plant_params:
            return self.plant_params[name]
        for spec in PLANT_SPECS:
            if spec.name == name:
                return spec.default
        raise KeyError(f'unknown plant parameter {name!r}')

    @property
    def wall_position_m(self) -> float:
        """Wall surface position x_wall [m]."""
        return self.plant_value('wall.position')

    @property
    def wall_stiffness_n_per_m(self) -> float:
        """Wall stiffness k_e [N/m]."""
        return self.plant_value('wall.stiffness')

    def contact_value(self, name: str, default: Any = None) -> Any:
        """A controller parameter in force after the switch (contact, else free gains)."""
        if name in self.contact_gains:
            return self.contact_gains[name]
        return self.free_gains.get(name, default)


# --- validation helpers ------------------------------------------------------------------------

class _Checker:
    """Builds error messages that name the source, the dotted key and the rule."""

    def __init__(self, source):
        self.source = source

    def fail(self, key, rule):
        raise ScenarioError(f'{self.source}: {key}: {rule}' if key else
                            f'{self.source}: {rule}')

    def mapping(self, value, key, allowed, required=()):
        if value is None:
            self.fail(key, 'missing value: expected a mapping')
        if not isinstance(value, dict):
            self.fail(key, f'must be a mapping, found {type(value).__name__}' if key else
                      'a scenario is a mapping of its keys (name, free, ...), found '
                      f'{type(value).__name__}')
        for name in value:
            if not isinstance(name, str):
                self.fail(key, f'key {name!r}: keys must be text, found '
                          f'{type(name).__name__}')
            if name not in allowed:
                self.fail(self.join(key, name),
                          f'unknown key; allowed: {", ".join(sorted(allowed))}')
        for name in required:
            if name not in value:
                self.fail(self.join(key, name), 'missing required key')
            if value[name] is None:
                self.fail(self.join(key, name), 'missing value')
        return value

    @staticmethod
    def join(prefix, name):
        return f'{prefix}.{name}' if prefix else name

    def number(self, value, key, low=None, high=None, low_open=False, positive=False):
        """A finite float in [low, high] (``low_open``: (low, high]; ``positive``: > 0)."""
        if value is None:
            self.fail(key, 'missing value: expected a float')
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f'must be a float, found {type(value).__name__} {value!r}')
        rule = self._range(low, high, low_open or positive, 0.0 if positive else low)
        try:
            number = float(value)
        except OverflowError:
            self.fail(key, f'must be a float{rule}, found an integer of {len(str(abs(value)))} '
                      'digits')
        if not math.isfinite(number):
            self.fail(key, f'must be finite{rule}, found {number!r}')
        if positive and number <= 0.0:
            self.fail(key, f'must be > 0{rule}, found {number!r}')
        if low is not None and (number < low or (low_open and number == low)):
            self.fail(key, f'must be a float{rule}, found {number!r}')
        if high is not None and number > high:
            self.fail(key, f'must be a float{rule}, found {number!r}')
        return number

    @staticmethod
    def _range(low, high, open_low, shown_low):
        if low is None and high is None:
            return ''
        low_text = '-inf' if shown_low is None else f'{shown_low:g}'
        high_text = 'inf' if high is None else f'{high:g}'
        return f' in {"(" if open_low else "["}{low_text}, {high_text}]'

    def integer(self, value, key, low, high):
        if value is None:
            self.fail(key, 'missing value: expected an integer')
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f'must be an integer, found {type(value).__name__} {value!r}')
        if not low <= value <= high:
            shown = value if len(str(abs(value))) <= 20 else \
                f'an integer of {len(str(abs(value)))} digits'
            self.fail(key, f'must be an integer in [{low}, {high}], found {shown}')
        return value

    def text(self, value, key, allow_empty=True):
        if value is None:
            self.fail(key, 'missing value: expected a string')
        if not isinstance(value, str):
            self.fail(key, f'must be a string, found {type(value).__name__} {value!r}')
        if not allow_empty and not value.strip():
            self.fail(key, 'must not be empty')
        return value

    def parameters(self, value, key, specs, allowed_prefixes=None):
        """Validate a mapping of parameter names (dotted or nested) to values."""
        if value is None:
            self.fail(key, 'missing value: expected a mapping of parameters')
        if not isinstance(value, dict):
            self.fail(key, f'must be a mapping of parameters, found {type(value).__name__}')
        flat = {}
        self._flatten(value, '', key, flat)
        by_name = {spec.name: spec for spec in specs}
        checked = {}
        for name, item in flat.items():
            dotted = f'{key}.{name}'
            if name not in by_name:
                hint = ''
                if key != 'plant' and key != 'simulated_plant':
                    hint = ("; a law's own parameter (<law name>.<parameter>) needs the law: "
                            'controller.law in free.gains or pinned of this scenario')
                self.fail(dotted, 'unknown parameter' + hint + '; known: '
                          + ', '.join(sorted(by_name)))
            if allowed_prefixes is not None and not name.startswith(allowed_prefixes):
                self.fail(dotted, 'cannot be switched at contact; only '
                          + ', '.join(p + '*' for p in allowed_prefixes))
            if item is None:
                self.fail(dotted, f'missing value ({by_name[name].rule()})')
            try:
                checked[name] = validate_value(by_name[name], item)
            except ParameterError as error:
                self.fail(dotted, str(error))
        return checked

    def _flatten(self, mapping, prefix, key, flat):
        for name, item in mapping.items():
            if not isinstance(name, str):
                self.fail(f'{key}.{prefix}'.rstrip('.'), f'key {name!r}: keys must be text, '
                          f'found {type(name).__name__}')
            dotted = f'{prefix}{name}'
            if isinstance(item, dict):
                self._flatten(item, dotted + '.', key, flat)
            else:
                if dotted in flat:
                    self.fail(f'{key}.{dotted}', 'given twice (dotted and nested)')
                flat[dotted] = item


#: A scenario name: it becomes part of a run folder's name, so nothing that leaves it.
_NAME = re.compile(r'[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}')
_TOP_KEYS = ('name', 'description', 'duration', 'plant', 'free', 'contact', 'pinned',
             'simulated_plant')
_PLANT_NAMES = frozenset(spec.name for spec in PLANT_SPECS)
_CONTROLLER_NAMES = frozenset(spec.name for spec in CONTROLLER_SPECS)
#: Set by the run from ``duration``; refused in a scenario.
_RUN_OWNED = ('plant.duration',)


def _raw_parameters(value):
    """A section's parameters as written (dotted names), {} when it is not a mapping."""
    if not isinstance(value, dict):
        return {}
    try:
        return flatten_parameters(value)
    except TypeError:  # keys that are not text: the section's own check says so
        return {}


def _law_specs(check, document):
    """The own parameters (:mod:`.law_parameters`) of the law the document names.

    Loaded only when a controller section gives a name the controller's table lacks: the law
    is ``controller.law`` of ``pinned``, else of ``free.gains``, else the default.
    """
    free = document.get('free') if isinstance(document, dict) else None
    free = free if isinstance(free, dict) else {}
    contact = document.get('contact') if isinstance(document, dict) else None
    contact = contact if isinstance(contact, dict) else {}
    pinned = _raw_parameters(document.get('pinned'))
    gains = _raw_parameters(free.get('gains'))
    given = set(pinned) | set(gains) | set(_raw_parameters(contact.get('gains')))
    if not given - _PLANT_NAMES - _CONTROLLER_NAMES:
        return ()
    from flexlink_impedance_controller.control.law_interface import DEFAULT_LAW
    from flexlink_impedance_controller.control.law_parameters import law_own_specs
    where = 'pinned' if 'controller.law' in pinned else 'free.gains'
    law = pinned.get('controller.law', gains.get('controller.law', DEFAULT_LAW))
    if not isinstance(law, str):
        return ()  # refused by the parameter's own rule
    try:
        return law_own_specs(law)
    except InputError as error:
        check.fail(f'{where}.controller.law', str(error))


def _free_desired(check, value, key):
    check.mapping(value, key, ('kind', 'start', 'rate', 'position'), ('kind',))
    kind = check.text(value['kind'], f'{key}.kind')
    if kind == TrajectoryKind.RAMP:
        check.mapping(value, key, ('kind', 'start', 'rate'), ('kind', 'start', 'rate'))
        return DesiredTrajectory(TrajectoryKind.RAMP,
                                 start_m=check.number(value['start'], f'{key}.start',
                                                      *POSITION_RANGE_M),
                                 rate_m_per_s=check.number(value['rate'], f'{key}.rate',
                                                           *RATE_RANGE_M_PER_S))
    if kind == TrajectoryKind.CONSTANT:
        check.mapping(value, key, ('kind', 'position'), ('kind', 'position'))
        return DesiredTrajectory(TrajectoryKind.CONSTANT,
                                 position_m=check.number(value['position'],
                                                         f'{key}.position',
                                                         *POSITION_RANGE_M))
    check.fail(f'{key}.kind', f"must be 'ramp' or 'constant', found {kind!r}")


def _contact_desired(check, value, key, wall_position):
    check.mapping(value, key, ('kind', 'offset_from_wall', 'position'), ('kind',))
    kind = check.text(value['kind'], f'{key}.kind')
    if kind != TrajectoryKind.CONSTANT:
        check.fail(f'{key}.kind', "must be 'constant' (the constrained-phase x_d is fixed), "
                   f'found {kind!r}')
    has_offset = 'offset_from_wall' in value
    has_position = 'position' in value
    if has_offset == has_position:
        check.fail(f'{key}', 'give exactly one of offset_from_wall or position')
    if has_offset:
        offset = check.number(value['offset_from_wall'], f'{key}.offset_from_wall',
                              high=POSITION_RANGE_M[1] - POSITION_RANGE_M[0], positive=True)
        return DesiredTrajectory(TrajectoryKind.CONSTANT,
                                 position_m=wall_position + offset), offset
    position = check.number(value['position'], f'{key}.position', *POSITION_RANGE_M)
    if position <= wall_position:
        check.fail(f'{key}.position', f'must lie behind the wall surface (> wall.position = '
                   f'{wall_position:g} m), found {position!r}')
    return DesiredTrajectory(TrajectoryKind.CONSTANT, position_m=position), None


def scenario_from_dict(document: dict[str, Any], source: str = '<mapping>', raw_text: str = ''
                       ) -> 'Scenario':
    """Validate a parsed scenario mapping.

    Parameters
    ----------
    document : dict
        The scenario as parsed from YAML.
    source : str
        Name used in error messages (the file name).
    raw_text : str
        The YAML text, kept for bag metadata.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming ``source``, the dotted key and the rule broken.
    """
    check = _Checker(source)
    if document is None:
        check.fail('<document>', 'empty file: expected a mapping with name and free')
    check.mapping(document, '', _TOP_KEYS, ('name', 'free'))
    name = check.text(document['name'], 'name', allow_empty=False)
    if not _NAME.fullmatch(name):
        check.fail('name', f'must be letters, digits, _ . - (at most 64, not starting with . '
                   f'or -): it names the run folder; found {name!r}')
    description = check.text(document.get('description', ''), 'description')
    duration = DEFAULT_DURATION_S
    if 'duration' in document:
        duration = check.number(document['duration'], 'duration', high=MAX_DURATION_S,
                                positive=True)
    own = _law_specs(check, document)
    controller_specs = CONTROLLER_SPECS + own
    controller_names = _CONTROLLER_NAMES | {spec.name for spec in own}
    pinned = {}
    if 'pinned' in document:
        pinned = check.parameters(document['pinned'], 'pinned',
                                  PLANT_SPECS + controller_specs)
    plant = {}
    if 'plant' in document:
        plant = check.parameters(document['plant'], 'plant', PLANT_SPECS)
    for section, values in (('plant', plant), ('pinned', pinned)):
        for owned in _RUN_OWNED:
            if owned in values:
                check.fail(f'{section}.{owned}', "is set from the scenario's duration by "
                           'the run; use duration (or --duration)')
    plant.update({key: value for key, value in pinned.items() if key in _PLANT_NAMES})
    simulated = {}
    if 'simulated_plant' in document:
        simulated = check.parameters(document['simulated_plant'], 'simulated_plant',
                                     SIMULATED_PLANT_SPECS)

    free = check.mapping(document['free'], 'free', ('gains', 'desired'), ('desired',))
    free_gains = {}
    if 'gains' in free:
        free_gains = check.parameters(free['gains'], 'free.gains', controller_specs)
    free_gains.update({key: value for key, value in pinned.items()
                       if key in controller_names})
    free_desired = _free_desired(check, free['desired'], 'free.desired')

    wall_position = plant.get('wall.position',
                              next(s.default for s in PLANT_SPECS if s.name == 'wall.position'))
    contact_pinned = {}
    detection, contact_gains, contact_desired, offset = None, {}, None, None
    if 'contact' in document:
        contact = check.mapping(document['contact'], 'contact', ('detect', 'gains', 'desired'),
                                ('detect', 'desired'))
        detect = check.mapping(contact['detect'], 'contact.detect',
                               ('force_threshold', 'debounce_steps'),
                               ('force_threshold', 'debounce_steps'))
        detection = ContactDetection(
            check.number(detect['force_threshold'], 'contact.detect.force_threshold',
                         high=MAX_FORCE_THRESHOLD_N, positive=True),
            check.integer(detect['debounce_steps'], 'contact.detect.debounce_steps', 1,
                          MAX_DEBOUNCE_STEPS))
        if 'gains' in contact:
            contact_gains = check.parameters(
                contact['gains'], 'contact.gains', controller_specs,
                SWITCHABLE_PREFIXES + tuple(spec.name for spec in own if not spec.read_only))
            contact_pinned = {key: contact_gains.pop(key) for key in list(contact_gains)
                              if key in pinned}
        contact_desired, offset = _contact_desired(check, contact['desired'],
                                                   'contact.desired', wall_position)
    return Scenario(name=name, description=description, duration_s=duration,
                    plant_params=plant, free_gains=free_gains, free_desired=free_desired,
                    contact_detection=detection, contact_gains=contact_gains,
                    contact_desired=contact_desired, contact_offset_from_wall_m=offset,
                    pinned=pinned, contact_pinned=contact_pinned, simulated_plant=simulated,
                    source=str(source),
                    raw_text=raw_text, document=document)


def load_scenario(path: str | Path) -> 'Scenario':
    """Read and validate a scenario YAML file.

    Parameters
    ----------
    path : str or path-like
        The scenario file.

    Returns
    -------
    Scenario
        With ``raw_text`` holding the file's text.

    Raises
    ------
    ScenarioError
        When the file cannot be read, is not valid YAML or breaks the schema.
    """
    document, text = read_yaml(path, 'scenario file', ScenarioError)
    return scenario_from_dict(document, source=str(path), raw_text=text)

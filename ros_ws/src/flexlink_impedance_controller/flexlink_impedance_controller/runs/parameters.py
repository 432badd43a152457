"""The one parameter route of a run, shared by ``flexlink run`` and ``flexlink batch`` (no rclpy).

:func:`resolve_run` applies the one precedence of parameter values,

    defaults < parameter file < scenario file < ``--set``,

and returns a :class:`RunParameters`: the *effective scenario* (the scenario file with the
parameter file's values merged under its own and the ``--set`` overrides as its ``pinned``
section) and the values each node starts with. The node graph is started from exactly these
values (``params.yaml`` of the run folder, the effective scenario file given to the scenario
node and the recorder) and the batch engine runs exactly them, so the two engines cannot
disagree on a parameter.

Rules applied here, once:

* a ``--set`` name must be a plant or controller parameter; its value is checked by the
  parameter's own rule (:mod:`flexlink_msgs_py.params`);
* parameters that plant and controller share (``beam.*``, ``plant.modes``, ``plant.step``,
  ``control.period``) have one value in a run: a parameter file that gives the two nodes
  different values is refused; a simulated plant that differs from the design model is said
  explicitly (``--plant-set``, the scenario's ``simulated_plant``), for the plant only;
* the simulated plant is the nominal one with the changes of ``--plant-set`` and the
  scenario's ``simulated_plant`` (:func:`parse_plant_sets`, :func:`simulated_plant_values`,
  shared with ``flexlink design --plant-set``), and keeps at least ``design.modes`` modes;
* ``plant.duration`` is the run's: it comes from the scenario's ``duration`` (or
  ``--duration``), and a file or ``--set`` that gives it is refused;
* the design for the free-phase values is checked before anything starts
  (:func:`~flexlink_impedance_controller.control.core.design_for_values`);
* the chosen law's own parameters (:mod:`~flexlink_impedance_controller.control.law_parameters`)
  are parameters of the run: the parameter file's controller section, the scenario and
  ``--set`` take them, other names of that form are refused (:func:`run_law` finds the law
  first);
* ``controller.law`` names a law (:func:`.law_interface.load_law`),
  and a law other than the built-in ``sliding_mode`` is given the run's first measurement
  once before anything starts: one that raises or gives a non-finite command is refused
  (:func:`probe_law`).
"""

import copy
from dataclasses import dataclass, field
import math
from typing import Any, Mapping, Optional, Sequence

import yaml

from flexlink_msgs_py.params import (
    flatten_parameters, load_params_file, parse_set_option, ParameterError)
from flexlink_plant.params import PLANT_SPECS, PlantSettings, SIMULATED_PLANT_SPECS

from flexlink_impedance_controller.control.law_interface import (
    ControlLaw, DEFAULT_LAW, Desired, LawError, load_law, Measurement)
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.control.core import design_for_values
from flexlink_impedance_controller.scenario.schema import (
    MAX_DURATION_S, Scenario, scenario_from_dict, ScenarioError)
from flexlink_impedance_controller.scenario.schedule import ScenarioSchedule
from flexlink_impedance_controller.design.settings import (
    check_plant_modes, CONTROLLER_NODE_SPECS, CONTROLLER_SPECS)
from flexlink_impedance_controller.control.law_parameters import (
    law_in_file, law_in_sets, law_name_in, law_own_specs)

__all__ = ['RunParameters', 'resolve_run', 'parse_plant_sets', 'simulated_plant_values',
           'probe_law', 'run_law',
           'PLANT_NODE', 'CONTROLLER_NODE', 'SHARED_NAMES',
           'RUN_SPECS', 'RECORDER_WINDOW', 'MAX_RUN_STEPS']

#: Node names (parameter-file sections).
PLANT_NODE = 'flexlink_plant'
CONTROLLER_NODE = 'impedance_controller'
#: Every parameter a run may set, plant's and controller's.
RUN_SPECS = PLANT_SPECS + tuple(s for s in CONTROLLER_NODE_SPECS if s not in PLANT_SPECS)
#: Parameters of both nodes: one value per run.
SHARED_NAMES = frozenset(s.name for s in PLANT_SPECS) & frozenset(
    s.name for s in CONTROLLER_NODE_SPECS)
#: Most plant steps a run may have: both engines keep every step in memory for the analysis
#: (the batch engine's series, the whole bag read back), so the run length is bounded before
#: anything starts (1e6 steps: 1000 s at 1 kHz).
MAX_RUN_STEPS = 1_000_000
#: Steps the plant may run ahead of the recorder in ``flexlink run`` unless a file, the
#: scenario or ``--set`` gives ``sync.recorder_window`` (well under the QoS depth).
RECORDER_WINDOW = 500

_PLANT_NAMES = frozenset(s.name for s in PLANT_SPECS)
_SIMULATED_NAMES = frozenset(s.name for s in SIMULATED_PLANT_SPECS)
_CONTROLLER_OWN = frozenset(s.name for s in CONTROLLER_SPECS)


@dataclass(frozen=True)
class RunParameters:
    """Everything a run starts from.

    Attributes
    ----------
    scenario : Scenario
        The effective scenario (``raw_text`` is its YAML, ready for a file).
    plant : dict
        The plant node's values (every ``PLANT_SPECS`` name), ``plant.duration`` excluded
        from the run's own choice (see :meth:`plant_node_values`).
    controller : dict
        The controller node's values (every ``CONTROLLER_NODE_SPECS`` name and the chosen
        law's own parameters).
    checked : tuple or None
        ``(design, analysis, warnings)`` of the free-phase values, when resolved with the
        design check (the engine starts from it instead of designing again).
    """

    scenario: Scenario
    plant: dict
    controller: dict
    checked: Optional[tuple] = field(default=None, compare=False, repr=False)

    def plant_node_values(self) -> dict[str, Any]:
        """The plant node's start values in ``flexlink run``.

        ``plant.duration`` is the scenario's (the plant publishes the last state and stops),
        ``sync.recorder_window`` is :data:`RECORDER_WINDOW` unless the run's layers set it.
        """
        values = dict(self.plant)
        values['plant.duration'] = float(self.scenario.duration_s)
        if 'sync.recorder_window' not in self.scenario.plant_params:
            values['sync.recorder_window'] = RECORDER_WINDOW
        return values


def _parse_sets(sets, own=(), law=DEFAULT_LAW):
    pinned = {}
    specs = RUN_SPECS + tuple(own)
    known = {spec.name for spec in specs}
    for text in sets:
        name = text.partition('=')[0].strip() if isinstance(text, str) else ''
        if isinstance(text, str) and '=' in text and name not in known:
            raise ParameterError(f'--set {text!r}: unknown parameter {name!r}: not a plant or '
                                 f'controller parameter, nor one of controller.law = {law!r}; '
                                 'known: ' + ', '.join(sorted(known)))
        name, value = parse_set_option(text, specs)
        pinned[name] = value
    return pinned


def run_law(scenario, sets=(), params_file=None):
    """The law a run chooses: ``controller.law`` of ``--set``, the scenario's ``pinned``,
    its ``free.gains``, the parameter file, else ``sliding_mode``, and its own parameters.

    Returns
    -------
    (str, tuple of ParamSpec)
        The name and :func:`~.law_parameters.law_own_specs` of it.

    Raises
    ------
    LawError
        Naming the scenario and the law.
    """
    name = law_in_sets(sets)
    if name is None:
        name = law_name_in(scenario.pinned, scenario.free_gains)
        if 'controller.law' not in scenario.free_gains and params_file is not None:
            name = law_in_file(params_file, CONTROLLER_NODE) or name
    try:
        return name, law_own_specs(name)
    except LawError as error:
        raise LawError(f'{scenario.source}: {error}') from None


def parse_plant_sets(texts: Sequence[str]) -> dict:
    """The changes of the simulated plant given as ``--plant-set NAME=VALUE`` texts.

    Parameters
    ----------
    texts : sequence of str
        ``name=value``, ``name`` a ``beam.*`` parameter or ``plant.modes``
        (:data:`flexlink_plant.params.SIMULATED_PLANT_SPECS`); a later text
        replaces an earlier one of the same name.

    Returns
    -------
    dict
        Name -> value, each checked by its parameter's rule.

    Raises
    ------
    ParameterError
        Naming the text: not ``NAME=VALUE``, a name the simulated plant cannot change (with
        the names it can), or a value its rule refuses.
    """
    changes = {}
    for text in texts:
        name, value = parse_set_option(text, SIMULATED_PLANT_SPECS, '--plant-set')
        changes[name] = value
    return changes


def simulated_plant_values(values: Mapping, changes: Mapping,
                           design_modes: Optional[int] = None) -> dict:
    """The simulated plant's values: the nominal ones with the simulated plant's changes.

    The one rule of ``flexlink run``, ``batch``, ``sweep`` (:func:`resolve_run`) and
    ``flexlink design --plant-set``: only ``beam.*`` and ``plant.modes`` may differ from the
    model the controller designs on, and the simulated plant keeps at least ``design.modes``
    modes (the controller measures them).

    Parameters
    ----------
    values : mapping
        The nominal values (holding ``plant.modes``).
    changes : mapping
        ``beam.*`` or ``plant.modes`` name -> value, already checked by its rule
        (:func:`parse_plant_sets`, a scenario's ``simulated_plant``).
    design_modes : int, optional
        ``design.modes`` the simulated plant must have at least (not checked when None).

    Returns
    -------
    dict
        A new dict: ``values`` with ``changes`` applied.

    Raises
    ------
    ValueError
        A name in ``changes`` that is not a simulated-plant parameter.
    ParameterError
        The simulated plant has fewer modes than ``design_modes``.
    """
    unknown = sorted(set(changes) - _SIMULATED_NAMES)
    if unknown:
        raise ValueError(f'simulated plant changes: expected beam.* or plant.modes, found '
                         f'{", ".join(unknown)}')
    simulated = dict(values)
    simulated.update(changes)
    if design_modes is not None:
        check_plant_modes(simulated['plant.modes'], design_modes)
    return simulated


def _file_layer(params_file, own=()):
    """The parameter file's values: (plant section, controller section) as one run layer.

    ``own``: the chosen law's own parameters, names of the controller's section too.
    """
    own_names = {CONTROLLER_NODE: [spec.name for spec in own]}
    plant = load_params_file(params_file, (PLANT_NODE,), PLANT_SPECS, own_names)
    controller = load_params_file(params_file, (CONTROLLER_NODE,),
                                  CONTROLLER_NODE_SPECS + tuple(own), own_names)
    for name in sorted(SHARED_NAMES & set(plant) & set(controller)):
        if plant[name] != controller[name]:
            raise ParameterError(
                f'{params_file}: {name} is {plant[name]!r} for {PLANT_NODE} but '
                f'{controller[name]!r} for {CONTROLLER_NODE}: a run has one value for the '
                'parameters both nodes share (put it in the /** section)')
    for name in sorted(SHARED_NAMES & set(controller)):
        plant.setdefault(name, controller[name])
    if 'plant.duration' in plant:
        raise ParameterError(f"{params_file}: plant.duration is set from the scenario's "
                             'duration by the run; use duration (or --duration)')
    own_names = _CONTROLLER_OWN | {spec.name for spec in own}
    return plant, {n: v for n, v in controller.items() if n in own_names}


def _check_duration(duration):
    if isinstance(duration, bool) or not isinstance(duration, (int, float)):
        raise ScenarioError(f'--duration {duration!r}: must be a number of seconds')
    duration = float(duration)
    if not (math.isfinite(duration) and 0.0 < duration <= MAX_DURATION_S):
        raise ScenarioError(f'--duration {duration!r}: must be in (0, {MAX_DURATION_S:g}] s')
    return duration


def resolve_run(scenario: Scenario, sets: Sequence[str] = (), params_file: str | None = None,
                duration: float | None = None, plant_sets: Sequence[str] = (), *,
                check_design: bool = True, with_text: bool = True) -> 'RunParameters':
    """Apply the one precedence and check the result; return the run's parameters.

    Parameters
    ----------
    scenario : Scenario
        As loaded from its file.
    sets : sequence of str
        ``name=value`` overrides (``--set``): pinned for the whole run.
    params_file : path, optional
        ROS parameter file (sections ``/**``, ``flexlink_plant``, ``impedance_controller``).
    duration : float, optional
        Simulated duration [s] replacing the scenario's.
    plant_sets : sequence of str
        ``name=value`` (``--plant-set``) for the simulated plant only (``beam.*``,
        ``plant.modes``): the controller keeps designing on the nominal values.
    check_design : bool
        Design for the free-phase values and refuse them here (default). A caller that builds
        the controller right after (sweeps) may leave it to the controller, which raises the
        same ``DesignError``.
    with_text : bool
        Write the effective scenario's YAML text (``raw_text``, for files and bags); sweeps
        that keep no file skip it (``raw_text`` is then '').

    Returns
    -------
    RunParameters

    Raises
    ------
    ScenarioError, ParameterError
        A bad override, file or combination, naming it.
    DesignError
        When the design for the free-phase values is refused.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f'scenario must be a Scenario, found {type(scenario).__name__}')
    law_name, own = run_law(scenario, sets, params_file)
    pinned = _parse_sets(sets, own, law_name)
    if duration is not None:
        duration = _check_duration(duration)
    document = copy.deepcopy(scenario.document)
    header = []
    if params_file is not None:
        file_plant, file_controller = _file_layer(params_file, own)
        if file_plant:
            document['plant'] = dict(file_plant, **flatten_parameters(document.get('plant') or {}))
        if file_controller:
            free = document['free'] = dict(document['free'])
            free['gains'] = dict(file_controller, **flatten_parameters(free.get('gains') or {}))
        header.append(f'--params-file {params_file}')
    if pinned:
        document['pinned'] = dict(flatten_parameters(document.get('pinned') or {}), **pinned)
        header.append(' '.join(f'--set {text}' for text in sets))
    if plant_sets:
        document['simulated_plant'] = dict(
            flatten_parameters(document.get('simulated_plant') or {}),
            **parse_plant_sets(plant_sets))
        header.append(' '.join(f'--plant-set {text}' for text in plant_sets))
    if duration is not None:
        document['duration'] = duration
        header.append(f'--duration {duration:g}')
    if header:
        text = (f'# effective scenario of a run: {scenario.source} {" ".join(header)}\n'
                + yaml.safe_dump(document, sort_keys=False)) if with_text else ''
        effective = scenario_from_dict(document, source=scenario.source, raw_text=text)
    else:
        effective = scenario
    plant: dict[str, Any] = {spec.name: spec.default for spec in PLANT_SPECS}
    plant.update(effective.plant_params)
    controller: dict[str, Any] = {spec.name: spec.default
                                  for spec in CONTROLLER_NODE_SPECS + tuple(own)}
    controller.update({name: plant[name] for name in SHARED_NAMES})
    controller.update(effective.free_gains)
    for name in SHARED_NAMES & set(effective.free_gains):
        plant[name] = controller[name]
    # The simulated plant only; a mode count of its own is checked here, the nominal one by
    # the design check.
    changes = effective.simulated_plant
    try:
        plant = simulated_plant_values(
            plant, changes, controller['design.modes'] if 'plant.modes' in changes else None)
    except ParameterError as error:
        raise ParameterError(f'{scenario.source}: simulated plant: {error}') from None
    try:
        PlantSettings.from_values(plant)
    except ParameterError as error:
        raise ParameterError(f'{scenario.source}: {error}') from None
    steps = int(round(effective.duration_s * 1e9)) // int(round(plant['plant.step'] * 1e9))
    if steps < 2:
        raise ScenarioError(f'{scenario.source}: duration {effective.duration_s:g} s refused: '
                            f'a run needs at least 2 plant steps (plant.step = '
                            f'{plant["plant.step"]:g} s)')
    if steps > MAX_RUN_STEPS:
        raise ScenarioError(f'{scenario.source}: duration {effective.duration_s:g} s refused: '
                            f'{steps} plant steps of {plant["plant.step"]:g} s, more than the '
                            f'{MAX_RUN_STEPS} a run keeps in memory for its analysis; '
                            'shorten the duration or lengthen plant.step')
    try:
        law = load_law(controller['controller.law'])
    except LawError as error:
        raise LawError(f'{scenario.source}: {error}') from None
    checked = None
    if check_design:
        try:
            checked = design_for_values(controller)
        except DesignError as error:
            raise free_phase_refused(scenario, error) from None
        if controller['controller.law'] != DEFAULT_LAW:
            probe_law(law, checked, plant, effective, controller['controller.law'])
    return RunParameters(effective, plant, controller, checked)


def free_phase_refused(scenario: Scenario, error: DesignError) -> DesignError:
    """The error of a run whose free-phase gains the design refuses (named by its scenario)."""
    return DesignError(f'{scenario.source}: free-phase gains refused: {error}')


def probe_law(law: type[ControlLaw], checked: tuple[Any, Any, list[str]],
              plant_values: dict[str, Any], scenario: Scenario, name: str) -> None:
    """Give a law the run's first measurement once, on a copy; refuse it if it fails there.

    A law that raises, or gives a command that is not a finite number, at the first control
    instant of the run would only hold the plant's initial command for the whole run; it is
    refused before anything starts instead.

    Parameters
    ----------
    law : type
        The law's class (:func:`~flexlink_impedance_controller.control.law_interface.load_law`).
    checked : tuple
        ``(design, analysis, warnings)`` of the free-phase values.
    plant_values : dict
        The simulated plant's values.
    scenario : Scenario
        The effective scenario (its x_d at t = 0).
    name : str
        ``controller.law`` as given.

    Raises
    ------
    LawError
        One line naming the scenario, the law and what went wrong.
    """
    from flexlink_plant.plant import plant_from_values

    plant = plant_from_values(plant_values)
    x, x_dot, force, q, q_dot = plant.measurements()
    state = plant.state
    n_modes = plant.model.n_modes
    measurement = Measurement(float(state[0]), float(state[n_modes + 1]), q, q_dot, x, x_dot,
                              force)
    desired = Desired(*ScenarioSchedule(scenario, plant.step_ns).desired(0.0))
    label = f'{scenario.source}: controller.law = {name!r}'
    try:
        instance = law(checked[0])
        if law.starts_from_measurement:
            instance.reset(measurement)
        u = float(instance.command(measurement, desired))
    except Exception as error:  # a user's law: whatever it raises is reported
        reason = ' '.join(f'{type(error).__name__}: {error}'.split())
        raise LawError(f'{label} refused: its first command raises ({reason})') from None
    if not math.isfinite(u):
        raise LawError(f'{label} refused: its first command is {u!r}, not a finite number')

"""ROS-free batch engine: one scenario, the same plant, controller and schedule code as the nodes.

The loop below is the lockstep node graph written as one function, in the same order:

1. the plant's state of step k (what the plant publishes),
2. the scenario's schedule sees the contact force of step k and, when contact detection
   completes, switches the controller's gains (validated as the controller's on-set callback
   does) and x_d,
3. the scenario's x_d(t_k) (what it publishes on ``desired_tip`` stamped k),
4. the controller swaps in a staged design, then computes the command for step k,
5. the plant integrates step k -> k + 1 exactly with that command held.

Because the nodes run exactly these calls on the same inputs, a lockstep ROS run and a batch
run of one scenario give the same trajectories.
"""

import copy
from dataclasses import dataclass, field
import math

import numpy as np
import yaml

from flexlink_msgs_py.params import (parse_set_option, ParameterError, resolve_parameters,
                                     validate_value)
from flexlink_plant.params import plant_from_values, PLANT_SPECS
from flexlink_plant.plant import PlantDiverged

from .analysis import RunData
from .design import DesignError
from .runtime import CONTROLLER_NODE_SPECS, ControllerCore
from .scenario import scenario_from_dict, ScenarioSchedule

__all__ = ['BatchResult', 'run_batch', 'effective_scenario', 'split_overrides', 'plant_values_for',
           'controller_values_for']


@dataclass
class BatchResult:
    """Outcome of :func:`run_batch`.

    Attributes
    ----------
    run : RunData
        The time series.
    exit_code : int
        0 when the scenario ran to its end, 1 when a switch was refused or the plant stopped.
    reason : str
        Why the run ended.
    plant_values, controller_values : dict
        The parameters the run started with.
    """

    run: RunData
    exit_code: int
    reason: str
    plant_values: dict = field(default_factory=dict)
    controller_values: dict = field(default_factory=dict)


def split_overrides(sets):
    """Sort ``--set name=value`` texts into plant and controller overrides.

    A ``beam.*`` or ``plant.modes`` override goes to both (they share the beam).

    Returns
    -------
    (list of str, list of str)
    """
    plant_names = {spec.name for spec in PLANT_SPECS}
    controller_names = {spec.name for spec in CONTROLLER_NODE_SPECS}
    plant, controller = [], []
    for text in sets:
        name = text.partition('=')[0].strip()
        if name not in plant_names and name not in controller_names:
            raise ParameterError(f'--set {text!r}: unknown parameter {name!r}; known: '
                                 + ', '.join(sorted(plant_names | controller_names)))
        if name in plant_names:
            plant.append(text)
        if name in controller_names:
            controller.append(text)
    return plant, controller


def _layered(specs, node_name, scenario_values, where, sets, params_file):
    """Defaults, then the parameter file, then the scenario's values, then ``--set``."""
    values = resolve_parameters(specs, params_file=params_file, node_names=(node_name,))
    by_name = {spec.name: spec for spec in specs}
    for name, value in scenario_values.items():
        if name not in by_name:
            raise ParameterError(f'{where}: unknown parameter {name!r}')
        values[name] = validate_value(by_name[name], value)
    for text in sets:
        name, value = parse_set_option(text, specs)
        values[name] = value
    return values


def plant_values_for(scenario, sets=(), params_file=None):
    """Plant parameters of a run: defaults, parameter file, scenario ``plant:``, ``--set``."""
    return _layered(PLANT_SPECS, 'flexlink_plant', scenario.plant_params,
                    f'{scenario.source}: plant', split_overrides(sets)[0], params_file)


def controller_values_for(scenario, sets=(), params_file=None):
    """Controller parameters of a run: defaults, file, scenario ``free.gains``, ``--set``."""
    return _layered(CONTROLLER_NODE_SPECS, 'impedance_controller', scenario.free_gains,
                    f'{scenario.source}: free.gains', split_overrides(sets)[1], params_file)


def effective_scenario(scenario, sets=(), duration=None):
    """The scenario as a run executes it: ``--set`` plant overrides and ``--duration`` applied.

    A plant override (for example ``wall.position``) goes into the scenario's ``plant``
    section and the scenario is validated again, so that everything derived from it (the
    contact x_d ``offset_from_wall``, the predicted steady state) follows the wall actually
    simulated. Controller overrides only change the free-phase start values and are not part
    of the scenario.

    Returns
    -------
    Scenario
        With ``raw_text`` the YAML of the effective document (the original text when nothing
        was overridden).
    """
    plant_sets = split_overrides(sets)[0]
    if not plant_sets and duration is None:
        return scenario
    document = copy.deepcopy(scenario.document)
    plant = dict(scenario.plant_params)
    for text in plant_sets:
        name, value = parse_set_option(text, PLANT_SPECS)
        plant[name] = value
    document['plant'] = plant
    if duration is not None:
        duration = float(duration)
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f'--duration must be finite and > 0, found {duration!r}')
        document['duration'] = duration
    header = (f'# effective scenario of a run: {scenario.source}'
              + (f' with --set {" --set ".join(plant_sets)}' if plant_sets else '')
              + (f' --duration {duration:g}' if duration is not None else '') + '\n')
    text = header + yaml.safe_dump(document, sort_keys=False)
    return scenario_from_dict(document, source=scenario.source, raw_text=text)


def run_batch(scenario, sets=(), duration=None, params_file=None, progress=None):
    """Run ``scenario`` without ROS.

    Parameters
    ----------
    scenario : Scenario
        From :func:`flexlink_impedance_controller.scenario.load_scenario`.
    sets : sequence of str
        ``name=value`` overrides of plant or controller parameters.
    duration : float, optional
        Simulated duration [s] replacing the scenario's.
    params_file : path, optional
        ROS parameter file (sections ``/**``, ``flexlink_plant``, ``impedance_controller``).
    progress : callable, optional
        ``progress(t_s)`` called every simulated second.

    Returns
    -------
    BatchResult
    """
    scenario = effective_scenario(scenario, sets, duration)
    plant_values = plant_values_for(scenario, sets, params_file)
    controller_values = controller_values_for(scenario, sets, params_file)
    # The controller's design model and the plant describe the same beam.
    for name in ('plant.modes',) + tuple(n for n in plant_values if n.startswith('beam.')):
        controller_values[name] = plant_values[name]
    plant = plant_from_values(plant_values)
    model = plant.model
    try:
        controller = ControllerCore(controller_values)
    except DesignError as error:
        raise DesignError(f'{scenario.source}: free-phase gains refused: {error}') from None
    schedule = ScenarioSchedule(scenario, plant.step_ns)

    n_steps = int(round(scenario.duration_s * 1e9)) // plant.step_ns + 1
    events = []
    exit_code, reason = 0, f'duration {scenario.duration_s:g} s reached'
    # Per-step values go into lists and one state array; the series are assembled after the
    # loop. The calls and their order are those of the node graph (module docstring).
    states = np.full((n_steps, plant.n_states), np.nan)
    times, xs, x_dots, forces, x_ds = [], [], [], [], []
    commands, surfaces, etas, impedance_errors = [], [], [], []
    first_command = plant.last_command
    law = controller.law
    step_ns = plant.step_ns
    steps_per_second = int(round(1.0 / plant.step_s))
    update, desired, finished = schedule.update, schedule.desired, schedule.finished
    measurements = plant.measurements
    for k in range(n_steps):
        x, x_dot, force, q_k, q_dot_k = measurements()
        states[k] = plant.state
        t_s = plant.step_index * step_ns * 1e-9
        times.append(t_s)
        xs.append(x)
        x_dots.append(x_dot)
        forces.append(force)
        failed = None
        actions = update(k, force)
        for action in actions:
            if action.what == 'contact_gains':
                accepted, why = controller.try_set(action.parameters)
                if not accepted:
                    failed = f'switch at t = {action.time_s:.3f} s refused: {why}'
            else:
                accepted, why = True, (f'x_d = {action.desired_position_m:g} m; '
                                       f'{action.reason}')
            events.append({'time_s': action.time_s, 'what': action.what,
                           'accepted': accepted, 'reason': why or action.reason})
        if failed is not None:
            exit_code, reason = 1, failed
            break
        if finished(k):
            break  # the last state is not answered, as in the node graph
        x_d, x_d_dot, x_d_ddot = desired(t_s)
        x_ds.append(x_d)
        u = controller.compute(x, x_dot, q_k, q_dot_k, force, x_d, x_d_dot, x_d_ddot)
        s_k, impedance_error, eta = law.last_step()[:3]
        commands.append(u)
        surfaces.append(s_k)
        etas.append(eta)
        impedance_errors.append(impedance_error)
        try:
            plant.step(u)
        except (PlantDiverged, ValueError) as error:
            exit_code, reason = 1, f'plant stopped: {error}'
            break
        if progress is not None and plant.step_index % steps_per_second == 0:
            progress(plant.step_index * plant.step_s)
    size = len(times)
    if size < 2:
        raise PlantDiverged(f'the run ended after its first state: {reason}')
    n_modes = model.n_modes
    z = states[:size]
    q, q_dot = z[:, 1:n_modes + 1], z[:, n_modes + 2:]
    force = np.array(forces)
    # The command held over the step into each state: the initial one, then u_0, u_1, ...
    held = np.array([first_command] + commands[:size - 1])

    def padded(values):
        column = np.full(size, np.nan)
        column[:len(values)] = values
        return column

    run = RunData(
        t=np.array(times), theta=z[:, 0].copy(), theta_dot=z[:, n_modes + 1].copy(),
        q=q.copy(), q_dot=q_dot.copy(), x=np.array(xs), x_dot=np.array(x_dots), force=force,
        tau=plant.hub_torques(z, held, force), u=padded(commands), x_d=padded(x_ds),
        s=padded(surfaces), eta=padded(etas), impedance_error=padded(impedance_errors),
        events=events,
        metadata={'scenario': scenario, 'engine': 'batch', 'plant': plant_values,
                  'controller': controller_values, 'exit_code': exit_code,
                  'end_reason': reason})
    return BatchResult(run, exit_code, reason, plant_values, controller_values)

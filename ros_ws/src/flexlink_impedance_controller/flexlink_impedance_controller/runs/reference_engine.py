"""ROS-free batch engine: one scenario, the same plant, controller and schedule code as the nodes.

The loop below is the lockstep node graph written as one function, in the same order:

1. the plant's state of step k (what the plant publishes),
2. at a control instant (a whole multiple of ``control.period``): x_d(t_k) as the scenario
   decided it from the states up to k - 1 (what it published on ``desired_tip`` stamped k
   after the state of k - 1), then the controller swaps in a staged design and computes the
   command for step k, which the plant's command gate judges
   (:class:`flexlink_msgs_py.lockstep.CommandGate`); between control instants the plant holds
   the command,
3. the scenario's schedule sees the contact force of step k and, when contact detection
   completes, switches the controller's gains (validated as the controller's on-set callback
   does) and x_d: pipelined, what it decides from the state of step k applies from step
   k + 1, so the controller's step k never waits for the scenario,
4. the plant integrates step k -> k + 1 exactly with that command held.

A refused switch ends the run with exit code 1 as in the graph: the plant steps on with the
command held and the state of the next control instant is the last one (unanswered).

With ``control.delay_steps = 1`` the command computed at instant k is the plant's command of
instant k + 1 (judged by the gate then); the first instant applies the held command (0), and
``u``, ``s``, ``eta`` and ``impedance_error`` are stored at the instant the command applies,
as the graph stamps them. After a refused switch the command computed last still applies, so
the run ends one control instant later than without the delay, as in the graph.

The parameters come from :func:`~flexlink_impedance_controller.runs.parameters.resolve_run`, the
route ``flexlink run`` takes too. Because the nodes run exactly these calls on the same inputs,
a lockstep ROS run and a batch run of one scenario give the same trajectories.
"""

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from flexlink_msgs_py.contract import ScenarioEvent
from flexlink_msgs_py.lockstep import CommandGate, GateMode
from flexlink_msgs_py.plant_protocol import DelayQueue, Taken, TakenSource
from flexlink_plant.plant import FlexiblePlant, PlantDiverged, plant_from_values

from flexlink_impedance_controller.runs.data import RunData
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.runs.parameters import (
    free_phase_refused, resolve_run, RunParameters)
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.scenario.schedule import ScenarioSchedule, SwitchAction
from flexlink_impedance_controller.scenario.schema import Scenario

__all__ = ['BatchResult', 'BuiltRun', 'build_resolved', 'run_batch', 'run_resolved',
           'apply_actions']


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
    faults : dict
        Command-gate fault name -> count (as the plant node counts them on ``plant_faults``).
    """

    run: RunData
    exit_code: int
    reason: str
    plant_values: dict = field(default_factory=dict)
    controller_values: dict = field(default_factory=dict)
    faults: dict = field(default_factory=dict)


def _apply(gate, t_ns, taken: Taken, faults):
    """The command the plant applies at control instant ``t_ns`` (its gate's verdict)."""
    gate.open(t_ns)  # the plant published the state of this instant
    if taken.source is TakenSource.FIRST:
        return gate.held  # delay 1, the first instant: no command can exist yet
    verdict = gate.offer(t_ns, taken.value)
    if verdict.fault is not None:
        faults[verdict.fault.value] = faults.get(verdict.fault.value, 0) + 1
    return verdict.value


def apply_actions(actions: list[SwitchAction], controller: ControllerCore,
                  events: list[dict[str, Any]]) -> str | None:
    """Carry out the schedule's switch actions of one step, as the scenario node does.

    Parameters
    ----------
    actions : list of SwitchAction
        From :meth:`ScenarioSchedule.update`.
    controller : ControllerCore
        Gains are validated and staged (:meth:`ControllerCore.try_set`).
    events : list
        The run's events; one dict per action carried out is appended (``time_s``,
        ``what``, ``accepted``, ``reason``, the node's ``scenario_events`` entries).

    Returns
    -------
    str or None
        Why the run ends (a refused switch), else None. Nothing after a refusal is done.
    """
    for action in actions:
        accepted, why = True, action.describe()
        if action.what == ScenarioEvent.CONTACT_GAINS:
            accepted, refusal = controller.try_set(action.parameters)
            if not accepted:
                why = refusal
        events.append({'time_s': action.time_s, 'what': action.what, 'accepted': accepted,
                       'reason': why})
        if not accepted:
            return f'switch at t = {action.time_s:.3f} s refused: {why}'
    return None


@dataclass
class BuiltRun:
    """Everything one run needs, built from its resolved parameters (:func:`build_resolved`).

    Attributes
    ----------
    scenario : Scenario
        The effective scenario (``--set`` plant overrides and ``--duration`` applied).
    plant_values, controller_values : dict
        Resolved parameters.
    plant : FlexiblePlant
    controller : ControllerCore
    schedule : ScenarioSchedule
    """

    scenario: Scenario
    plant_values: dict
    controller_values: dict
    plant: FlexiblePlant
    controller: ControllerCore
    schedule: ScenarioSchedule


def build_resolved(parameters: RunParameters,
                   make_plant: Callable[[dict], FlexiblePlant] = plant_from_values,
                   make_core: Callable[..., ControllerCore] = ControllerCore) -> BuiltRun:
    """Plant, controller and schedule of resolved parameters: what both engines run.

    Parameters
    ----------
    parameters : RunParameters
        From :func:`~flexlink_impedance_controller.runs.parameters.resolve_run`.
    make_plant : callable
        ``make_plant(plant_values)``: a plant in its initial state (a sweep's gives a copy of
        one built once).
    make_core : callable
        ``make_core(controller_values, checked)``: the controller core (a sweep's remembers
        its validations).

    Returns
    -------
    BuiltRun

    Raises
    ------
    DesignError
        When the free-phase gains are refused (named by the scenario).
    """
    if not isinstance(parameters, RunParameters):
        raise TypeError(f'parameters must be RunParameters, found '
                        f'{type(parameters).__name__}')
    scenario = parameters.scenario
    plant_values, controller_values = parameters.plant, parameters.controller
    plant = make_plant(plant_values)
    try:
        controller = make_core(controller_values, parameters.checked)
    except DesignError as error:
        raise free_phase_refused(scenario, error) from None
    schedule = ScenarioSchedule(scenario, plant.step_ns)
    return BuiltRun(scenario, plant_values, controller_values, plant, controller, schedule)


def run_batch(scenario: Scenario, sets: Sequence[str] = (), duration: float | None = None,
              params_file: str | None = None, progress: Callable[..., object] | None = None,
              plant_sets: Sequence[str] = ()) -> 'BatchResult':
    """Run ``scenario`` without ROS.

    Parameters
    ----------
    scenario : Scenario
        From :func:`flexlink_impedance_controller.scenario.schema.load_scenario`.
    sets : sequence of str
        ``name=value`` overrides of plant or controller parameters (pinned for the run).
    duration : float, optional
        Simulated duration [s] replacing the scenario's.
    params_file : path, optional
        ROS parameter file (sections ``/**``, ``flexlink_plant``, ``impedance_controller``).
    progress : callable, optional
        ``progress(t_s)`` called every simulated second.
    plant_sets : sequence of str
        ``name=value`` for the simulated plant only (``--plant-set``).

    Returns
    -------
    BatchResult
    """
    return run_resolved(resolve_run(scenario, sets, params_file, duration, plant_sets),
                        progress)


def run_resolved(parameters, progress=None):
    """Run resolved parameters (:func:`.parameters.resolve_run`).

    Parameters
    ----------
    parameters : RunParameters
    progress : callable, optional
        ``progress(t_s)`` called every simulated second.

    Returns
    -------
    BatchResult
    """
    built = build_resolved(parameters)
    scenario, plant, controller, schedule = (built.scenario, built.plant, built.controller,
                                             built.schedule)
    plant_values, controller_values = built.plant_values, built.controller_values
    model = plant.model
    period_ns = controller.grid.period_ns
    delay = plant_values['control.delay_steps']
    gate = CommandGate(plant_values['command.max_abs'], GateMode.LOCKSTEP, plant.last_command,
                       lead_ns=delay * period_ns)
    faults = {}
    is_control_instant = controller.is_control_instant
    lead_steps = delay * controller.grid.ratio  # the controller's outputs are stamped ahead
    # The plant node's delay queue: a command is stamped with the instant it applies at (delay
    # 1: the next one); the first instant of a delayed run applies the held command, no gate.
    queue = DelayQueue(controller.grid, delay, plant.time_ns)
    lead_ns = queue.lead_ns

    n_steps = int(round(scenario.duration_s * 1e9)) // plant.step_ns + 1
    events = []
    exit_code, reason = 0, f'duration {scenario.duration_s:g} s reached'
    # Per-step values go into lists and one state array; the series are assembled after the
    # loop. The calls and their order are those of the node graph (module docstring).
    states = np.full((n_steps, plant.n_states), np.nan)
    times, xs, x_dots, forces, x_ds = [], [], [], [], []
    commands, surfaces, etas, impedance_errors = [], [], [], []
    first_command = applied = plant.last_command
    applied_commands = []
    n_modes = model.n_modes
    step_ns = plant.step_ns
    steps_per_second = int(round(1.0 / plant.step_s))
    update, desired, finished = schedule.update, schedule.desired, schedule.finished
    measurements = plant.measurements
    ending = False  # a switch was refused: stepping on to the next control instant
    for k in range(n_steps):
        x, x_dot, force, q_k, q_dot_k = measurements()
        states[k] = plant.state
        t_s = plant.step_index * step_ns * 1e-9
        times.append(t_s)
        xs.append(x)
        x_dots.append(x_dot)
        forces.append(force)
        if finished(k):
            break  # the last state is not answered, as in the node graph
        t_ns = k * step_ns
        if ending:
            if is_control_instant(t_ns):
                taken = queue.take(t_ns)
                if taken.source is TakenSource.MISSING:
                    break  # the graph's plant waits here for a command that never comes
                # delay 1: the command computed at the last answered instant still applies
                applied = _apply(gate, t_ns, taken, faults)
            for column in (x_ds, commands, surfaces, etas, impedance_errors):
                column.append(np.nan)
        elif is_control_instant(t_ns):
            # x_d of the phase decided from the states up to k - 1 (pipelined scenario).
            x_d, x_d_dot, x_d_ddot = desired(t_s)
            x_ds.append(x_d)
            u = controller.compute(x, x_dot, q_k, q_dot_k, force, x_d, x_d_dot, x_d_ddot,
                                   float(states[k, 0]), float(states[k, n_modes + 1]))
            s_k, impedance_error, eta = controller.last_outputs()
            commands.append(u)
            surfaces.append(s_k)
            etas.append(eta)
            impedance_errors.append(impedance_error)
            queue.push(t_ns + lead_ns, u)
            applied = _apply(gate, t_ns, queue.take(t_ns), faults)
        else:
            for column in (x_ds, commands, surfaces, etas, impedance_errors):
                column.append(np.nan)  # no controller output at this step
        # The schedule sees step k after the controller answered it: a switch applies from
        # step k + 1. A refused switch ends the run as in the graph: the plant steps on with
        # the command held and publishes the state of the next control instant unanswered.
        if not ending:
            failed = apply_actions(update(k, force), controller, events)
            if failed is not None:
                exit_code, reason, ending = 1, failed, True
        applied_commands.append(applied)
        try:
            plant.step(applied)
        except (PlantDiverged, ValueError) as error:
            exit_code, reason = 1, f'plant stopped: {error}'
            break
        if progress is not None and plant.step_index % steps_per_second == 0:
            progress(plant.step_index * plant.step_s)
    size = len(times)
    if size < 2:
        raise PlantDiverged(f'the run ended after its first state: {reason}')
    z = states[:size]
    q, q_dot = z[:, 1:n_modes + 1], z[:, n_modes + 2:]
    force = np.array(forces)
    # The command held over the step into each state: the initial one, then the applied ones.
    held = np.array([first_command] + applied_commands[:size - 1])

    def padded(values, lead=lead_steps):
        # the controller's outputs at the instant they apply (lead_steps later with a delay)
        column = np.full(size, np.nan)
        values = values[:max(size - lead, 0)]
        column[lead:lead + len(values)] = values
        return column

    run = RunData(
        t=np.array(times), theta=z[:, 0].copy(), theta_dot=z[:, n_modes + 1].copy(),
        q=q.copy(), q_dot=q_dot.copy(), x=np.array(xs), x_dot=np.array(x_dots), force=force,
        tau=plant.hub_torques(z, held, force), u=padded(commands), x_d=padded(x_ds, 0),
        s=padded(surfaces), eta=padded(etas), impedance_error=padded(impedance_errors),
        events=events,
        metadata={'scenario': scenario, 'engine': 'batch', 'plant': plant_values,
                  'controller': controller_values, 'exit_code': exit_code,
                  'end_reason': reason, 'faults': faults})
    return BatchResult(run, exit_code, reason, plant_values, controller_values, faults)

"""ROS 2 node ``flexlink_plant``: the flexible link and the wall on the topic contract.

The node converts messages and parameters to and from :class:`~flexlink_plant.plant.
FlexiblePlant`; all physics lives there.

Clocks
------
``lockstep`` (default)
    The state of step k is published, and the plant advances to k + 1 only when a command
    stamped with step k's stamp arrives. Stepping starts once a command publisher has been
    discovered; when no command comes for ``lockstep.resend_period`` the current state is sent
    again (discovery may lose a first message; a restarted controller picks the loop up), and
    after ``lockstep.warn_timeout`` a warning is logged once. No step is ever taken on
    invented input.
``realtime``
    A wall-clock timer steps at ``plant.step`` with the latest valid command held; a step
    whose command did not come in time is counted as late and ``realtime.fallback`` (hold the
    last command or apply zero) is applied. Over its first
    :data:`~flexlink_msgs_py.plant_protocol.REALTIME_CHECK_TICKS` ticks the
    plant measures its timer and says whether it holds ``plant.step`` (median period within
    2 %, 99th percentile under two periods). A median period off by more than 2 %, or a
    real-time factor under 0.95 (``lockstep.judge_timer``), is a run in slow motion: the plant
    stops,
    saying so with the measured figures (an error, and a ``realtime_budget`` status of level
    2 on ``plant_faults``, on which the scenario ends the run). A median that holds with a
    longer tail is a warning (level 1) and the run goes on; so is a later window that no
    longer holds (said once). Taking the steps a late tick missed back to back was measured
    too: the bursts of states outran the controller and the loop diverged sooner
    (bench/README.md).

Either way the plant is the time source and publishes ``clock`` (``/clock`` in the root
namespace).

Sampling
--------
A command is needed only at control instants, the whole multiples of ``control.period``
(a whole multiple of ``plant.step``); between them the plant steps on, holding the command,
and publishes every step's state. Commands are judged by
:class:`flexlink_msgs_py.lockstep.CommandGate`, the rule the batch engine applies too.

Protocol
--------
The rules of the exchange are ROS-free objects of :mod:`flexlink_msgs_py.plant_protocol`,
called here with plain values: :class:`~flexlink_msgs_py.plant_protocol.DelayQueue` (the
commands that came before their instant and what applies at each control instant, shared with
the reference engine), :class:`~flexlink_msgs_py.plant_protocol.RealtimeSteps` (the realtime
command of each step, late steps and the timer's judgement),
:class:`~flexlink_msgs_py.plant_protocol.StartGate` (when the first state is published) and
:class:`~flexlink_msgs_py.plant_protocol.ResendWatchdog` (when a waiting plant sends its state
again). This node converts messages and parameters, logs and publishes.

Delay
-----
With ``control.delay_steps = 1`` the command applied at control instant k is the one the
controller computed from the state of instant k - 1 (stamped k); it may arrive before the
plant has published the state of k and is kept until then. At the first control instant
of a run (or after a reset) no command can exist yet: the plant applies the held command
(0 at the start). In lockstep the plant waits on the answer to its previous control
instant's state, so when none comes it sends that state again before the current one.
A controller with another ``control.delay_steps`` than the plant's is recognised by its first
command (:class:`~flexlink_msgs_py.lockstep.CommandGate`): the plant logs one line naming the
mismatch, takes no step on it and stops; the scenario then ends the run with exit 1.
"""

import math
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_srvs.srv import Trigger

from flexlink_msgs_py import contract
from flexlink_msgs_py.ros import codec
from flexlink_msgs_py.ros.executors import run_node, take_waiting, wall_timer
from flexlink_msgs_py.lockstep import CommandGate, FlowWindow, GateMode, SamplingGrid, STOP_LEVEL
from flexlink_msgs_py.params import LIFECYCLE_SPECS, ParameterError
from flexlink_msgs_py.plant_protocol import (
    BudgetOutcome, DelayQueue, RealtimeSteps, ResendWatchdog, StartGate, StartState)
from flexlink_msgs_py.ros.qos import qos_profile
from flexlink_msgs_py.ros.ros_params import check_startup_arguments, declare_specs, ParameterGuard

from flexlink_plant.params import Clock, PLANT_SPECS, PlantSettings, RealtimeFallback
from flexlink_plant.plant import PlantDiverged, plant_from_values
from flexlink_plant.contact import WallParameters

__all__ = ['PlantNode', 'main']

_SIM_TIME_REFUSAL = ('use_sim_time = true refused: the plant is the time source (it publishes '
                     'the clock other nodes run on with use_sim_time); it runs on wall time')


def _refuse_sim_time(parameters):
    result = SetParametersResult(successful=True)
    for parameter in parameters:
        if parameter.name == 'use_sim_time' and parameter.value:
            result.successful = False
            result.reason = _SIM_TIME_REFUSAL
    return result


_MARKER_POINTS = 31


class PlantNode(Node):
    """The plant node (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('flexlink_plant', **kwargs)
        if self.get_parameter('use_sim_time').value:
            raise ParameterError(_SIM_TIME_REFUSAL)
        self.add_on_set_parameters_callback(_refuse_sim_time)
        self.values = declare_specs(self, PLANT_SPECS + LIFECYCLE_SPECS)
        check_startup_arguments(self)
        settings = PlantSettings.from_values(self.values)
        self.plant = plant_from_values(self.values)
        self.model = self.plant.model
        self.grid = SamplingGrid.from_seconds(settings.plant_step, settings.control_period)
        self._delay = settings.control_delay_steps
        self._clock_mode = Clock(settings.plant_clock)
        self.gate = CommandGate(settings.command_max_abs, GateMode(settings.plant_clock),
                                self.plant.last_command,
                                lead_ns=self._delay * self.grid.period_ns,
                                period_ns=self.grid.period_ns)
        self._guard = ParameterGuard(PLANT_SPECS + LIFECYCLE_SPECS, self.values,
                                     check=self._check_values)
        self.add_on_set_parameters_callback(self._guard)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._pending_wall = None
        self.window = FlowWindow(self.values['sync.recorder_window'], self.plant.step_ns)
        codec.prepare(self.model.n_modes)

        qos = qos_profile()
        self._pub_joint = self.create_publisher(contract.JOINT_STATES.python_class,
                                                contract.JOINT_STATES.name, qos)
        self._pub_modal = self.create_publisher(contract.MODAL_STATES.python_class,
                                                contract.MODAL_STATES.name, qos)
        self._pub_tip = self.create_publisher(contract.TIP_STATE.python_class,
                                              contract.TIP_STATE.name, qos)
        self._pub_wrench = self.create_publisher(contract.CONTACT_WRENCH.python_class,
                                                 contract.CONTACT_WRENCH.name, qos)
        self._pub_clock = self.create_publisher(contract.CLOCK.python_class,
                                                contract.CLOCK.name, qos)
        self._pub_marker = self.create_publisher(contract.BEAM_MARKER.python_class,
                                                 contract.BEAM_MARKER.name, qos)
        self._pub_faults = self.create_publisher(contract.PLANT_FAULTS.python_class,
                                                 contract.PLANT_FAULTS.name, qos)
        # Raw: commands are read from their bytes (flexlink_msgs_py.ros.codec), and the states
        # are published as bytes.
        self._sub_command = self.create_subscription(
            contract.COMMAND.python_class, contract.COMMAND.name, self._on_commands, qos,
            raw=True)
        self._sub_progress = self.create_subscription(
            contract.RECORDER_PROGRESS.python_class, contract.RECORDER_PROGRESS.name,
            self._on_recorder_progress, qos)
        self.create_subscription(contract.SCENARIO_EVENTS.python_class,
                                 contract.SCENARIO_EVENTS.name, self._on_scenario_event, qos)
        self._run_ended_at = None
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/resume', self._on_resume)

        self.paused = False
        self.stopped = None
        self._failed = False  # stopped on a fault: a diverged state, a delay mismatch
        self.fault_counts = {}
        self._unreadable = 0  # command messages that are no AccelStamped
        self._applied = self.plant.last_command  # the command held over the current step
        # Commands that came before their control instant; the first instant; the states to
        # send again (delay 1).
        self.queue = DelayQueue(self.grid, self._delay, self.plant.time_ns)
        self.realtime = RealtimeSteps(self.queue, self._hold_on_late())
        self._start = StartGate(self.values['lockstep.start_delay'],
                                self.values['lockstep.warn_timeout'], time.monotonic())
        self._watchdog = ResendWatchdog(self.values['lockstep.resend_period'],
                                        self.values['lockstep.warn_timeout'], time.monotonic())
        self._pending_command = None  # lockstep: command for the current step, awaiting sync
        self._published_ns = None
        self._next_marker_ns = 0
        self._started = False

        if self._clock_mode is Clock.LOCKSTEP:
            self._timer = wall_timer(self, 0.05, self._lockstep_watchdog)
        else:
            self._timer = wall_timer(self, self.plant.step_s, self._realtime_tick)
            self._start.created_s = time.monotonic()
        self.get_logger().info(
            f'{self.model.n_modes} modes, step {self.plant.step_s:g} s, clock '
            f'{self.values["plant.clock"]}, wall at {self.plant.wall.position:g} m '
            f'(k_e {self.plant.wall.stiffness:g} N/m, '
            f'{"enabled" if self.plant.wall.enabled else "disabled"})')

    # --- parameters ---------------------------------------------------------------------

    def _hold_on_late(self):
        return RealtimeFallback(self.values['realtime.fallback']) is RealtimeFallback.HOLD

    @property
    def late_steps(self):
        """Realtime: control instants whose command was late."""
        return self.realtime.late_steps

    def _check_values(self, values):
        WallParameters.from_values(values)
        PlantSettings.from_values(values)

    def _on_parameters_set(self, parameters):
        names = {p.name for p in parameters}
        self.values.update(self._guard.candidate(parameters))
        if names & set(WallParameters.TABLE.names):
            self._pending_wall = WallParameters.from_values(self.values)  # at the next step
        if 'state.max_abs' in names:
            self.plant.state_bound = self.values['state.max_abs']
        if 'command.max_abs' in names:
            self.gate.max_abs = self.values['command.max_abs']
        self.realtime.hold_on_late = self._hold_on_late()
        self._start.start_delay_s = self.values['lockstep.start_delay']
        self._start.warn_timeout_s = self._watchdog.warn_timeout_s = \
            self.values['lockstep.warn_timeout']
        self._watchdog.resend_period_s = self.values['lockstep.resend_period']
        if 'sync.recorder_window' in names:
            recorded = self.window.recorded_ns
            self.window = FlowWindow(self.values['sync.recorder_window'], self.plant.step_ns)
            if recorded is not None:
                self.window.progress(recorded)

    # --- end of a run -------------------------------------------------------------------

    def _on_scenario_event(self, msg):
        if self._run_ended_at is None and any(
                event.get('what') == contract.ScenarioEvent.END
                for event in contract.read_events(msg)[1]):
            self._run_ended_at = time.monotonic()
            if self.stopped is None:
                self.stopped = 'the scenario ended the run'

    def end_code(self):
        """Exit code once the run is over and its messages are through, else None.

        With ``run.exit_on_end`` the plant exits after the scenario's end event, once the
        recorder (``sync.recorder_window`` > 0) has recorded the last state published and
        every subscriber has acknowledged what the plant sent (at most 10 s of waiting):
        with 1 when it stopped on a fault (a diverged state, a delay mismatch), else 0.
        """
        if not self.values['run.exit_on_end'] or self._run_ended_at is None:
            return None
        waited = time.monotonic() - self._run_ended_at
        if not self.window.recorded(self._published_ns or 0) and waited < 10.0:
            return None
        from rclpy.duration import Duration
        for publisher in self.publishers:
            publisher.wait_for_all_acked(Duration(seconds=2.0))
        self.get_logger().info('the scenario ended the run: exiting')
        return 1 if self._failed else 0

    # --- services -----------------------------------------------------------------------

    def _on_reset(self, request, response):
        # A clean lockstep exchange: the reset state gets the next control instant's stamp,
        # so no command computed for the old state (same stamp) can be taken for it, and the
        # stamps stay increasing (a bag never holds two different states with one stamp).
        period = self.grid.period_ns
        time_ns = (self.plant.time_ns // period + 1) * period
        self.plant.reset(self.values['initial.tip_position'], time_ns=time_ns)
        self.gate.reset()
        self._pending_command = None
        self.queue.reset(time_ns)
        self.stopped = None
        self._failed = False
        response.success = True
        response.message = (f'reset to tip position {self.values["initial.tip_position"]:g} m '
                            f'at t = {time_ns * 1e-9:.6f} s')
        self.get_logger().info(response.message)
        self._publish_state()
        self._try_step()
        return response

    def _on_pause(self, request, response):
        self.paused = True
        response.success = True
        response.message = f'paused at t = {self.plant.time_ns * 1e-9:.6f} s'
        return response

    def _on_resume(self, request, response):
        self.paused = False
        response.success = True
        response.message = f'resumed at t = {self.plant.time_ns * 1e-9:.6f} s'
        self._try_step()
        return response

    # --- faults -------------------------------------------------------------------------

    def _fault(self, kind, message, level=1):
        count = self.fault_counts.get(kind, 0) + 1
        self.fault_counts[kind] = count
        if count == 1:
            text = (f'{message} (further {kind} faults are counted on '
                    f'{contract.PLANT_FAULTS.name})')
            # One call site per severity: rclpy refuses a call site whose severity changes.
            if level >= 2:
                self.get_logger().error(text)
            else:
                self.get_logger().warning(text)
        self._pub_faults.publish(contract.build_events(
            self.plant.time_ns, [{'name': kind, 'level': level, 'message': message,
                                  'count': count}], self.get_name()))

    # --- lockstep -----------------------------------------------------------------------

    def _on_commands(self, data):
        """One wake-up takes the step's inputs: the recorder's progress, then every command."""
        self._take_progress()
        self._on_command(data)
        for data, _ in take_waiting(self._sub_command):
            self._on_command(data)

    def _on_command(self, data):
        try:
            t_ns, u = codec.read_command(data)
        except contract.ContractError as error:
            self._unreadable += 1
            if self._unreadable == 1:
                self.get_logger().error(f'{contract.COMMAND.name}: message refused: {error} '
                                        '(further ones are dropped silently)')
            return
        self._watchdog.command(time.monotonic())
        verdict = self.gate.offer(t_ns, u)
        if verdict.fault is not None:
            if verdict.fault.stops:
                if self.stopped is None:  # a controller this plant cannot run with
                    self.stopped = verdict.message
                    self._failed = True
                    self._fault(verdict.fault.value, verdict.message, level=STOP_LEVEL)
                return
            self._fault(verdict.fault.value, verdict.message)
        if verdict.value is None:
            return  # no step on this message
        self.queue.push(t_ns, verdict.value)
        if self._clock_mode is Clock.REALTIME or t_ns > self.gate.expected_ns:
            return  # realtime: taken at its tick; lockstep, delay 1: at its control instant
        self._pending_command = self.queue.take(t_ns).value
        self._try_step()

    def _on_recorder_progress(self, msg):
        self.window.progress(contract.stamp_to_ns(msg.stamp))
        self._take_progress()
        self._try_step()

    def _take_progress(self):
        for msg, _ in take_waiting(self._sub_progress):
            self.window.progress(contract.stamp_to_ns(msg.stamp))

    def _try_step(self):
        window = self.window
        while self._pending_command is not None and not self.paused and self.stopped is None:
            if not window.allows(self.plant.time_ns + self.plant.step_ns):
                return  # flow control: the next state would be more than window steps ahead
            u = self._pending_command
            self._pending_command = None
            if not self._advance(u):
                return
            self._publish_state()
            if not self.grid.is_control_instant(self.plant.time_ns):
                self._pending_command = u  # between control instants the command is held

    def _ready_to_start(self):
        """True once a command publisher is known and every subscriber had time to match."""
        state = self._start.check(time.monotonic(), self._sub_command.get_publisher_count(),
                                  self.window.ready)
        if state is StartState.RECORDER_OVERDUE:
            self.get_logger().warning(
                f'waiting for a bag recorder on {contract.RECORDER_PROGRESS.name} '
                f'(sync.recorder_window = {self.values["sync.recorder_window"]}); start '
                'one, or start the plant with sync.recorder_window:=0 to run without')
        return state is StartState.READY

    def _lockstep_watchdog(self):
        if self.stopped is not None:
            return
        if not self._started:
            if self._ready_to_start():
                self._started = True
                self._publish_state()
                self._try_step()
            return
        now = time.monotonic()
        if self.paused or self._pending_command is not None:
            self._watchdog.busy(now)
            return
        # The warning counts from the newest command (or step), not from the newest resend.
        decision = self._watchdog.check(now)
        if decision.warn:
            self._watchdog.warned()
            self.get_logger().warning(
                f'no command for the state at t = {self.plant.time_ns * 1e-9:.6f} s for '
                f'{decision.waited_s:.1f} s; waiting (no step is taken without a command)')
        if decision.resend:
            previous = self.queue.resend_first
            if previous is not None:
                # The command awaited answers the previous control instant's state.
                self._publish_sample(previous)
            self._publish_state(resend=True)
            self._watchdog.resent(now, decision)

    # --- realtime -----------------------------------------------------------------------

    def _realtime_tick(self):
        if self.paused or self.stopped is not None:
            return
        if not self._started:
            self._realtime_start()
            if not self._started:
                return
        self.realtime.tick(time.monotonic())
        # Commands that came before this tick (their callbacks may still be queued behind
        # it) are taken first: a command that is here is not late.
        for data, _ in take_waiting(self._sub_command):
            self._on_command(data)
        self._realtime_step()
        if self.stopped is None and self.realtime.budget_due():
            self._check_budget()

    def _check_budget(self):
        """Judge the timer over its last ``REALTIME_CHECK_TICKS`` ticks against ``plant.step``.

        The judgement is :meth:`RealtimeSteps.judge_budget
        <flexlink_msgs_py.plant_protocol.RealtimeSteps.judge_budget>`; here it is said.

        The first judgement (at start) is logged either way; a median period off by more
        than 2 % then stops the plant (slow motion). Later ones say once when the timer stops
        holding (a warning: the run goes on).
        """
        step_s = self.plant.step_s
        judgement = self.realtime.judge_budget(step_s)
        outcome, intervals = judgement.outcome, judgement.intervals
        verdict = judgement.verdict
        p50, p99, factor = verdict.p50_s, verdict.p99_s, verdict.factor
        if outcome is BudgetOutcome.QUIET:
            return
        if outcome is BudgetOutcome.NO_LONGER_HOLDS:
            self.get_logger().warning(
                f'realtime no longer holds plant.step: timer period over the last '
                f'{intervals} ticks p50 {p50 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, '
                f'real-time factor {factor:.3f} (from t = {self.plant.time_ns * 1e-9:.3f} '
                's; the machine got busier)')
            return
        figures = (f'timer period over the first {intervals} ticks p50 {p50 * 1e3:.3f} ms, '
                   f'p99 {p99 * 1e3:.3f} ms, real-time factor {factor:.3f} for plant.step = '
                   f'{step_s * 1e3:g} ms (target: median within 2 %, p99 under two periods)')
        if outcome is BudgetOutcome.HOLDS:
            self.get_logger().info(f'realtime holds plant.step: {figures}')
            return
        slow = outcome is BudgetOutcome.SLOW
        if slow:
            message = (f'realtime cannot hold plant.step on this machine now: {figures}; the '
                       'run would go on in slow motion, so the plant stops. The graph gets '
                       'less CPU per step than it needs: use lockstep (the default) for '
                       'numbers; for realtime run the graph in one process, on an idle '
                       'machine, or with a longer plant.step')
        else:
            message = (f'realtime holds plant.step on the median but not in the tail: '
                       f'{figures}; late ticks delay commands (counted as late)')
        event = {'name': contract.PlantEvent.REALTIME_BUDGET.value,
                 'level': STOP_LEVEL if slow else 1,
                 'message': message, 'period_p50_s': p50, 'period_p99_s': p99,
                 'realtime_factor': factor}
        if slow:
            self.get_logger().error(message)
            self.stopped = 'realtime cannot hold plant.step'
            self._failed = True
        else:
            self.get_logger().warning(message)
        self._pub_faults.publish(contract.build_events(self.plant.time_ns, [event],
                                                       self.get_name()))
        if slow:
            self._publish_realtime_stats()

    def _realtime_step(self):
        """One realtime step with the command of its instant, the held one or the fallback."""
        command = self.realtime.command(self.plant.time_ns, self._applied, self.gate.held)
        if command.late:
            late_steps = self.realtime.late_steps
            if late_steps == 1:
                self.get_logger().warning(
                    f'command for t = {self.plant.time_ns * 1e-9:.6f} s late; applying '
                    f'realtime.fallback = {self.values["realtime.fallback"]} (late steps are '
                    f'counted on {contract.PLANT_FAULTS.name})')
            if command.report:
                self._pub_faults.publish(contract.build_events(
                    self.plant.time_ns, [{'name': contract.PlantEvent.LATE_COMMAND.value,
                                          'level': 1, 'message': 'command late',
                                          'count': late_steps}],
                    self.get_name()))
        if self._advance(command.value):
            self._publish_state()

    def _realtime_start(self):
        """Start the realtime clock once the loop is closed.

        The initial state is published once the graph is connected (as in lockstep); the
        clock starts when the first valid command has come back for it, so that no step of
        the run is taken on a fallback while the other nodes are still starting. The state is
        sent again every ``lockstep.resend_period`` until then. Without any command publisher
        after ``lockstep.warn_timeout`` the clock starts on ``realtime.fallback``.
        """
        now = time.monotonic()
        if self._published_ns is None:
            alone = self._start.alone(now)
            if not (self._ready_to_start() or alone):
                return
            self._publish_state()
            if alone and self._sub_command.get_publisher_count() == 0:
                self.get_logger().warning('no command publisher: realtime stepping starts '
                                          'on realtime.fallback')
                self._started = True
            return
        if len(self.queue):
            self._started = True  # the loop is closed: the clock runs from the next tick
            return
        decision = self._watchdog.check(now)
        if decision.resend:
            self._publish_state(resend=True)
            if decision.warn:
                self._watchdog.warned()
                self.get_logger().warning(
                    'no command for the initial state yet; the realtime clock starts when '
                    'the first one arrives')

    def realtime_stats(self):
        """Step-period statistics of the realtime timer and the late-command count.

        Returns
        -------
        dict
            ``steps``, ``late_steps``, ``period_p50_s``, ``period_p99_s``, ``period_max_s``
            (wall-clock intervals between timer callbacks [s]) and ``realtime_factor``
            (simulated time of the steps over the wall time of their ticks; below 1, the run
            went slower than the wall clock).
        """
        return self.realtime.stats(self.plant.step_s)

    def _publish_realtime_stats(self):
        stats = self.realtime_stats()
        message = (f'{stats["steps"]} realtime steps, {stats["late_steps"]} with a late '
                   f'command; step period p50 {stats["period_p50_s"] * 1e3:.3f} ms, p99 '
                   f'{stats["period_p99_s"] * 1e3:.3f} ms, max {stats["period_max_s"] * 1e3:.3f}'
                   f' ms; real-time factor {stats["realtime_factor"]:.3f}')
        self.get_logger().info(message)
        self._pub_faults.publish(contract.build_events(
            self.plant.time_ns, [dict({'name': contract.PlantEvent.REALTIME_STATS.value,
                                       'level': 0, 'message': message}, **stats)],
            self.get_name()))

    # --- stepping and publishing --------------------------------------------------------

    def _advance(self, u):
        self._applied = u
        if self._pending_wall is not None:
            self.plant.set_wall(self._pending_wall)
            self._pending_wall = None
        try:
            self.plant.step(u)
        except PlantDiverged as error:
            self.stopped = str(error)
            self._failed = True
            self._fault(contract.PlantEvent.DIVERGED.value, f'plant stopped: {error}',
                        level=STOP_LEVEL)
            if self._clock_mode is Clock.REALTIME:
                self._publish_realtime_stats()
            return False
        duration = self.values['plant.duration']
        if duration > 0 and self.plant.time_ns >= contract.seconds_to_ns(duration):
            self._publish_state()
            self.stopped = f'duration {duration:g} s reached'
            self.get_logger().info(self.stopped)
            if self._clock_mode is Clock.REALTIME:
                self._publish_realtime_stats()
            return False
        return True

    def _publish_state(self, resend=False):
        plant = self.plant
        t_ns = plant.step_index * plant.step_ns
        sample = plant.sample()
        if t_ns != self._published_ns:
            instant = self.grid.is_control_instant(t_ns)
            self.queue.published(t_ns, sample)
            if self.gate.mode is GateMode.REALTIME or instant:
                self.gate.open(t_ns)
            if instant and self.gate.mode is GateMode.LOCKSTEP and self._delay:
                # delay 1: the command of this instant if it is already here (the held one at
                # the first instant, for which none can exist)
                u = self.queue.take(t_ns).command(self.gate.held)
                if u is not None:
                    self._pending_command = u
        self._published_ns = t_ns
        self._watchdog.published(time.monotonic(), resend)
        self._publish_sample(sample)

    def _publish_sample(self, sample):
        t_ns = sample.t_ns
        # The controller's inputs first (it answers once it has the three it reads), then
        # what only the scenario and the recorder read; each message's bytes written by the
        # codec.
        self._pub_modal.publish(codec.write_modal_states(t_ns, sample.q.tolist(),
                                                         sample.q_dot.tolist()))
        self._pub_tip.publish(codec.write_tip_state(t_ns, sample.x, sample.x_dot))
        self._pub_wrench.publish(codec.write_contact_wrench(t_ns, sample.force))
        self._pub_joint.publish(codec.write_joint_states(t_ns, sample.theta, sample.theta_dot,
                                                         sample.tau))
        self._pub_clock.publish(codec.write_clock(t_ns))
        period = self.values['marker.period']
        if period > 0 and t_ns >= self._next_marker_ns:
            self._next_marker_ns = t_ns + contract.seconds_to_ns(period)
            self._pub_marker.publish(self._marker(sample))

    def _marker(self, sample):
        from geometry_msgs.msg import Point
        from visualization_msgs.msg import Marker, MarkerArray
        length = self.model.beam.length
        along = np.linspace(0.0, length, _MARKER_POINTS)
        deflection = self.model.deflection(sample.q, along)
        cos_t, sin_t = math.cos(sample.theta), math.sin(sample.theta)
        link = Marker()
        link.header.frame_id = contract.WORLD_FRAME
        contract.ns_to_stamp(sample.t_ns, link.header.stamp)
        link.ns, link.id, link.type, link.action = 'link', 0, Marker.LINE_STRIP, Marker.ADD
        link.scale.x = 0.01
        link.color.r, link.color.g, link.color.b, link.color.a = 0.1, 0.4, 0.9, 1.0
        link.pose.orientation.w = 1.0
        link.points = [Point(x=float(s * cos_t - w * sin_t), y=float(s * sin_t + w * cos_t))
                       for s, w in zip(along, deflection)]
        wall = Marker()
        wall.header = link.header
        wall.ns, wall.id, wall.type, wall.action = 'wall', 1, Marker.CUBE, Marker.ADD
        wall.pose.position.x = float(length)
        wall.pose.position.y = float(self.plant.wall.position + 0.01)
        wall.pose.orientation.w = 1.0
        wall.scale.x, wall.scale.y, wall.scale.z = 0.2, 0.02, 0.2
        wall.color.r, wall.color.g, wall.color.b = 0.6, 0.6, 0.6
        wall.color.a = 0.8 if self.plant.wall.enabled else 0.0
        markers = MarkerArray()
        markers.markers = [link, wall]
        return markers


def main(args=None):
    """Entry point of ``plant_node`` (``ros2 run flexlink_plant plant_node``).

    Exits 2 with one line naming the parameter (and the parameter file) when the initial
    parameters are refused, 0 on SIGINT / SIGTERM.
    """
    run_node(PlantNode, 'flexlink_plant', args, outcome=PlantNode.end_code)


if __name__ == '__main__':
    main()

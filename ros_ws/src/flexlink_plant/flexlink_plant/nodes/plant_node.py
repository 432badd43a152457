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
    last command or apply zero) is applied. Over its first ``REALTIME_CHECK_TICKS`` ticks the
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
from flexlink_msgs_py.lockstep import (
    CommandGate, FlowWindow, GateMode, judge_timer, SamplingGrid, STOP_LEVEL)
from flexlink_msgs_py.params import LIFECYCLE_SPECS, ParameterError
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

#: Realtime: the timer ticks over which the plant judges its timer (the first ones: at start).
REALTIME_CHECK_TICKS = 500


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
        self.late_steps = 0
        self._tick_times = []  # realtime: wall time of every timer callback [s]
        self._budget_checked = False
        self._warned_budget = False
        self._applied = self.plant.last_command  # the command held over the current step
        self._commands = {}  # realtime: stamp -> valid command not applied yet
        self._early = None  # lockstep, delay 1: (t_ns, u) of a command ahead of the state
        self._pending_command = None  # lockstep: command for the current step, awaiting sync
        self._published_ns = None
        self._first_ns = self.plant.time_ns  # the first control instant (delay 1: no command)
        self._previous_sample = None  # delay 1: the state of the previous control instant
        self._instant_sample = None  # the state of the newest control instant
        self._last_activity = time.monotonic()  # newest command or (re)sent state
        self._waiting_since = time.monotonic()  # newest command or newly stepped state
        self._warned_waiting = False
        self._next_marker_ns = 0
        self._started = False
        self._discovered_at = None
        self._warned_recorder = False

        if self._clock_mode is Clock.LOCKSTEP:
            self._timer = wall_timer(self, 0.05, self._lockstep_watchdog)
        else:
            self._timer = wall_timer(self, self.plant.step_s, self._realtime_tick)
            self._created_at = time.monotonic()
        self.get_logger().info(
            f'{self.model.n_modes} modes, step {self.plant.step_s:g} s, clock '
            f'{self.values["plant.clock"]}, wall at {self.plant.wall.position:g} m '
            f'(k_e {self.plant.wall.stiffness:g} N/m, '
            f'{"enabled" if self.plant.wall.enabled else "disabled"})')

    # --- parameters ---------------------------------------------------------------------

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
        self._early = None
        self._commands.clear()
        self._first_ns = time_ns
        self._previous_sample = self._instant_sample = None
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
        self._last_activity = self._waiting_since = time.monotonic()
        self._warned_waiting = False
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
        if self._clock_mode is Clock.REALTIME:
            self._commands[t_ns] = verdict.value
            return
        if t_ns > self.gate.expected_ns:
            self._early = (t_ns, verdict.value)  # delay 1: for the next control instant
            return
        self._pending_command = verdict.value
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
        if self._sub_command.get_publisher_count() == 0:
            self._discovered_at = None
            return False
        now = time.monotonic()
        if self._discovered_at is None:
            self._discovered_at = now
        if now - self._discovered_at < self.values['lockstep.start_delay']:
            return False
        if not self.window.ready:
            if now - self._discovered_at > self.values['lockstep.warn_timeout'] and \
                    not self._warned_recorder:
                self._warned_recorder = True
                self.get_logger().warning(
                    f'waiting for a bag recorder on {contract.RECORDER_PROGRESS.name} '
                    f'(sync.recorder_window = {self.values["sync.recorder_window"]}); start '
                    'one, or start the plant with sync.recorder_window:=0 to run without')
            return False  # the recorder has not said it is ready
        return True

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
            self._last_activity = self._waiting_since = now
            return
        # The warning counts from the newest command (or step), not from the newest resend.
        waited = now - self._waiting_since
        if waited > self.values['lockstep.warn_timeout'] and not self._warned_waiting:
            self._warned_waiting = True
            self.get_logger().warning(
                f'no command for the state at t = {self.plant.time_ns * 1e-9:.6f} s for '
                f'{waited:.1f} s; waiting (no step is taken without a command)')
        idle = now - self._last_activity
        if idle > self.values['lockstep.resend_period']:
            if self._delay and self._previous_sample is not None:
                # The command awaited answers the previous control instant's state.
                self._publish_sample(self._previous_sample)
            self._publish_state(resend=True)
            self._last_activity = now - (idle - self.values['lockstep.resend_period'])

    # --- realtime -----------------------------------------------------------------------

    def _realtime_tick(self):
        if self.paused or self.stopped is not None:
            return
        if not self._started:
            self._realtime_start()
            if not self._started:
                return
        self._tick_times.append(time.monotonic())
        # Commands that came before this tick (their callbacks may still be queued behind
        # it) are taken first: a command that is here is not late.
        for data, _ in take_waiting(self._sub_command):
            self._on_command(data)
        self._realtime_step()
        if len(self._tick_times) % REALTIME_CHECK_TICKS == 1 and self.stopped is None and \
                len(self._tick_times) > 1:
            self._check_budget()

    def _check_budget(self):
        """Judge the timer over its last ``REALTIME_CHECK_TICKS`` ticks against ``plant.step``.

        The first judgement (at start) is logged either way; a median period off by more
        than 2 % then stops the plant (slow motion). Later ones say once when the timer stops
        holding (a warning: the run goes on).
        """
        ticks = self._tick_times[-REALTIME_CHECK_TICKS - 1:]
        step_s = self.plant.step_s
        verdict = judge_timer(ticks, step_s)
        p50, p99, factor, slow, holds = (verdict.p50_s, verdict.p99_s, verdict.factor,
                                         verdict.slow, verdict.holds)
        at_start = not self._budget_checked
        self._budget_checked = True
        if not at_start:
            if not holds and not self._warned_budget:
                self._warned_budget = True
                self.get_logger().warning(
                    f'realtime no longer holds plant.step: timer period over the last '
                    f'{len(ticks) - 1} ticks p50 {p50 * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, '
                    f'real-time factor {factor:.3f} (from t = {self.plant.time_ns * 1e-9:.3f} '
                    's; the machine got busier)')
            return
        figures = (f'timer period over the first {len(ticks) - 1} ticks p50 {p50 * 1e3:.3f} ms, '
                   f'p99 {p99 * 1e3:.3f} ms, real-time factor {factor:.3f} for plant.step = '
                   f'{step_s * 1e3:g} ms (target: median within 2 %, p99 under two periods)')
        if holds:
            self.get_logger().info(f'realtime holds plant.step: {figures}')
            return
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
        now_ns = self.plant.time_ns
        commands = self._commands
        for stamp in [s for s in commands if s < now_ns]:
            del commands[stamp]  # arrived after its tick: never applied
        if not self.grid.is_control_instant(now_ns):
            u = self._applied  # between control instants the command is held
        elif now_ns in commands:
            u = commands.pop(now_ns)
        elif self._delay and now_ns == self._first_ns:
            u = self.gate.held  # delay 1: no command can exist for the first instant
        else:
            self.late_steps += 1
            if self.late_steps == 1:
                self.get_logger().warning(
                    f'command for t = {self.plant.time_ns * 1e-9:.6f} s late; applying '
                    f'realtime.fallback = {self.values["realtime.fallback"]} (late steps are '
                    f'counted on {contract.PLANT_FAULTS.name})')
            if self.late_steps % 100 == 1:
                self._pub_faults.publish(contract.build_events(
                    self.plant.time_ns, [{'name': contract.PlantEvent.LATE_COMMAND.value,
                                          'level': 1, 'message': 'command late',
                                          'count': self.late_steps}],
                    self.get_name()))
            u = self.gate.held if RealtimeFallback(self.values['realtime.fallback']) is \
                RealtimeFallback.HOLD else 0.0
        if self._advance(u):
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
            alone = now - self._created_at > self.values['lockstep.warn_timeout']
            if not (self._ready_to_start() or alone):
                return
            self._publish_state()
            if alone and self._sub_command.get_publisher_count() == 0:
                self.get_logger().warning('no command publisher: realtime stepping starts '
                                          'on realtime.fallback')
                self._started = True
            return
        if self._commands:
            self._started = True  # the loop is closed: the clock runs from the next tick
            return
        if now - self._last_activity > self.values['lockstep.resend_period']:
            self._publish_state(resend=True)
            if now - self._waiting_since > self.values['lockstep.warn_timeout'] and \
                    not self._warned_waiting:
                self._warned_waiting = True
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
        ticks = np.array(self._tick_times)
        periods = np.diff(ticks) if len(ticks) > 1 else np.zeros(1)
        wall = ticks[-1] - ticks[0] if len(ticks) > 1 else 0.0
        return {'steps': len(ticks), 'late_steps': self.late_steps,
                'realtime_factor': float((len(ticks) - 1) * self.plant.step_s / wall)
                if wall > 0 else 0.0,
                'period_p50_s': float(np.percentile(periods, 50)),
                'period_p99_s': float(np.percentile(periods, 99)),
                'period_max_s': float(np.max(periods))}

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
            if instant:
                self._previous_sample, self._instant_sample = self._instant_sample, sample
            if self.gate.mode is GateMode.REALTIME or instant:
                self.gate.open(t_ns)
            if instant and self.gate.mode is GateMode.LOCKSTEP:
                self._take_early(t_ns)
        self._published_ns = t_ns
        self._last_activity = time.monotonic()
        if not resend:
            self._waiting_since = self._last_activity
        self._publish_sample(sample)

    def _take_early(self, t_ns):
        """Lockstep, delay 1: the command of the instant ``t_ns`` if it is already here."""
        if not self._delay:
            return
        if t_ns == self._first_ns:
            self._pending_command = self.gate.held  # no command can exist for it
        elif self._early is not None and self._early[0] == t_ns:
            self._pending_command = self._early[1]
            self._early = None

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

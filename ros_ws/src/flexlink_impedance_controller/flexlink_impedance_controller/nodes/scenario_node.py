"""ROS 2 node ``scenario``: sequences x_d and switches the controller's gains at contact.

At start it applies the scenario's plant parameters (wall, initial state) and free-phase gains
through the plant's and the controller's parameter services. Each group of parameters is one
``set_parameters_atomically`` call, so the controller validates and swaps in one design for the
whole set and never runs an intermediate combination (``ros2 param set`` makes the same call
for one parameter). Then it runs beside the lockstep loop, pipelined: for every state the
plant publishes (it listens to ``contact_wrench``) it runs the scenario schedule of
:mod:`flexlink_impedance_controller.scenario.schema` and answers with the ``desired_tip`` of the
next
step (stamped k + 1 for the state of step k), so what it decides from the state of step k
applies from step k + 1 and the controller's step k never waits for it (the critical path is
plant -> controller -> plant). A gain switch decided at step k is set once the controller has
computed step k, so it cannot reach step k: at once when k is no control instant (the
controller computed the last one, or the plant would not have stepped to k), else when the
state of step k + 1 arrives (the plant steps on only with the command of step k; with
``control.delay_steps = 1`` the command of step k is the answer to the state before it, so
the proof is the state after step k + ``control.period``). The
``desired_tip`` of step k + 1 is published only after the SetParameters call is answered, so
the new gains reach step k + 1. The first step's ``desired_tip`` is published on the first
state. Every switch is reported on ``scenario_events``. Every parameter request is sent
again when its response does not come within a second (a server that has not yet discovered
the client drops the response: :mod:`flexlink_msgs_py.services`). The node exits 0 when the
duration is reached, 1 when a switch or the initial parameters are refused, a parameter
service does not answer 30 requests, or the plant stops, 2 when the scenario file is refused.
"""

from collections import deque
from enum import Enum
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter

from flexlink_msgs_py import contract
from flexlink_msgs_py.ros import codec
from flexlink_msgs_py.ros.executors import run_node, wall_timer
from flexlink_msgs_py.lockstep import Reply, Responder, SamplingGrid, STOP_LEVEL
from flexlink_msgs_py.ros.qos import qos_profile
from flexlink_msgs_py.ros.ros_params import check_startup_arguments
from flexlink_msgs_py.services import RetriedCall
from flexlink_plant.params import PLANT_SPECS

from flexlink_impedance_controller.scenario.schema import load_scenario, ScenarioError
from flexlink_impedance_controller.scenario.schedule import ScenarioSchedule
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_impedance_controller.control.law_parameters import law_name_in, law_own_specs

__all__ = ['ScenarioNode', 'main']

#: Parameters a running node refuses to change: the scenario checks them instead.
_READ_ONLY = frozenset(spec.name for spec in PLANT_SPECS + CONTROLLER_NODE_SPECS
                       if spec.read_only)


class _Stage(Enum):
    """Where the node is in its start: waiting for services, starting, running the loop."""

    WAITING = 'waiting'
    STARTING = 'starting'
    RUNNING = 'running'


class _Named:
    """A (name, ParameterValue) pair shaped like rcl_interfaces/Parameter."""

    def __init__(self, name, value):
        self.name, self.value = name, value


class ScenarioNode(Node):
    """The scenario node (see the module docstring).

    Attributes
    ----------
    exit_code : int or None
        Set when the run has ended; ``main`` exits with it.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('scenario', **kwargs)
        self.declare_parameter('scenario_file', '', ParameterDescriptor(
            description='Scenario YAML file (schema in docs/scenarios.md)', read_only=True))
        self.declare_parameter('duration', 0.0, ParameterDescriptor(
            description="Simulated duration [s] replacing the file's; 0 keeps the file's",
            read_only=True))
        self.declare_parameter('plant_node', 'flexlink_plant', ParameterDescriptor(
            description="Name of the plant node (relative to this node's namespace)",
            read_only=True))
        self.declare_parameter('controller_node', 'impedance_controller', ParameterDescriptor(
            description="Name of the controller node (relative to this node's namespace)",
            read_only=True))
        check_startup_arguments(self)
        path = self.get_parameter('scenario_file').value
        if not path:
            raise ScenarioError('scenario: parameter scenario_file is required')
        self.scenario = load_scenario(path)
        #: Read-only parameters, the chosen law's own read-only ones included.
        self._read_only = _READ_ONLY | {
            spec.name for spec in law_own_specs(law_name_in(self.scenario.free_gains))
            if spec.read_only}
        duration = self.get_parameter('duration').value
        if duration < 0 or duration != duration:
            raise ScenarioError(f'scenario: duration = {duration!r} refused: must be >= 0')
        if duration > 0:
            from dataclasses import replace
            self.scenario = replace(self.scenario, duration_s=float(duration))
        self.exit_code = None
        self.end_reason = ''
        self.schedule = None
        self._ready = False
        self._responder = Responder()
        self._desired_ns = None  # stamp of the newest desired_tip published
        # stamp -> desired_tip, the newest two (for re-sent states)
        self._desired_msgs: dict[int, Any] = {}
        self._awaiting_step = None  # (stamp, callable): a switch waiting for a newer state
        self._held: deque[Any] = deque()  # states received while a switch is in flight
        self.grid = None
        self._answered_after_ns = 0
        self._busy = False
        self._deferred: list[Any] = []

        qos = qos_profile()
        self._pub_desired = self.create_publisher(contract.DESIRED_TIP.python_class,
                                                  contract.DESIRED_TIP.name, qos)
        self._pub_events = self.create_publisher(contract.SCENARIO_EVENTS.python_class,
                                                 contract.SCENARIO_EVENTS.name, qos)
        # Raw: the state's stamp and force are read from its bytes, and desired_tip is
        # published as bytes (flexlink_msgs_py.ros.codec).
        self.create_subscription(contract.CONTACT_WRENCH.python_class,
                                 contract.CONTACT_WRENCH.name, self._on_wrench, qos, raw=True)
        self._unreadable = 0
        codec.prepare()
        self.create_subscription(contract.PLANT_FAULTS.python_class, contract.PLANT_FAULTS.name,
                                 self._on_fault, qos)
        plant = self.get_parameter('plant_node').value
        controller = self.get_parameter('controller_node').value
        self._plant_set = self.create_client(SetParametersAtomically,
                                             f'{plant}/set_parameters_atomically')
        self._plant_get = self.create_client(GetParameters, f'{plant}/get_parameters')
        self._controller_set = self.create_client(SetParametersAtomically,
                                                  f'{controller}/set_parameters_atomically')
        self._controller_get = self.create_client(GetParameters,
                                                  f'{controller}/get_parameters')
        self._start_timer = wall_timer(self, 0.05, self._start)
        #: Service calls waiting for their response (:class:`RetriedCall`).
        self._calls: list[Any] = []
        wall_timer(self, 0.25, self._poll_calls)
        self._stage = _Stage.WAITING
        self.get_logger().info(f'scenario {self.scenario.name} from {self.scenario.source}, '
                               f'{self.scenario.duration_s:g} s')

    # --- service calls ------------------------------------------------------------------

    def _call(self, client, request, on_response, t_ns):
        """Send ``request`` (idempotent) until a response comes; end the run if none does."""
        def failed(reason):
            self._end(1, f'no answer from a parameter service: {reason}', t_ns)
        self._calls.append(RetriedCall(client, request, on_response, failed))

    def _poll_calls(self):
        self._calls = [call for call in self._calls if not call.poll()]

    # --- events -------------------------------------------------------------------------

    def _event(self, t_ns, what, accepted, reason, level=None, defer=False):
        level = (0 if accepted else 2) if level is None else level
        text = (f't = {t_ns * 1e-9:.3f} s: {what}: {"accepted" if accepted else "REFUSED"}'
                + (f' ({reason})' if reason else ''))
        # One call site per severity: rclpy refuses a call site whose severity changes.
        if accepted:
            self.get_logger().info(text)
        else:
            self.get_logger().error(text)
        if defer:
            # Start-up events wait for the first step, when every subscriber (the bag
            # recorder among them) is known to be matched.
            self._deferred.append((t_ns, what, accepted, reason, level))
            return
        self._publish_event(t_ns, what, accepted, reason, level)

    def _publish_event(self, t_ns, what, accepted, reason, level):
        self._pub_events.publish(contract.build_events(t_ns, [{
            'name': what, 'level': level, 'message': reason, 'time_s': f'{t_ns * 1e-9:.9f}',
            'what': what, 'accepted': str(bool(accepted)).lower(), 'reason': reason}],
            self.get_name()))

    def _end(self, code, reason, t_ns):
        if self.exit_code is not None:
            return
        self._event(t_ns, contract.ScenarioEvent.END.value, code == 0, reason,
                    level=0 if code == 0 else 2)
        self.exit_code = code
        self.end_reason = reason

    # --- start-up -----------------------------------------------------------------------

    @staticmethod
    def _request(values):
        request = SetParametersAtomically.Request()
        request.parameters = [Parameter(name, value=value).to_parameter_msg()
                              for name, value in values.items()]
        return request

    def _start(self):
        if self._stage is not _Stage.WAITING:
            return
        # The controller's get_parameters only when read-only gains must be checked: every
        # service more to discover delays the start of the loop.
        needed = [self._plant_set, self._plant_get, self._controller_set]
        if any(name in self._read_only for name in self.scenario.free_gains):
            needed.append(self._controller_get)
        if not all(client.service_is_ready() for client in needed):
            return
        self._stage = _Stage.STARTING
        self._call(self._plant_get, GetParameters.Request(
            names=['plant.step', 'control.period', 'control.delay_steps']),
            self._on_plant_step, 0)

    def _on_plant_step(self, response):
        step, period, delay = response.values
        self.grid = SamplingGrid.from_seconds(step.double_value, period.double_value)
        # The plant steps past t + this only on the controller's answer to the state of t.
        self._answered_after_ns = delay.integer_value * self.grid.period_ns
        # With a delay the plant re-sends its previous control instant's state too: keep
        # the answers to it.
        self._responder = Responder(depth=1 + delay.integer_value)
        self.schedule = ScenarioSchedule(self.scenario, self.grid.step_ns)
        plant_values, controller_values = self.schedule.initial_parameters()
        # Read-only parameters (beam, modes, steps, clock) cannot be set on a running node:
        # they are checked against the node's values instead.
        self._initial = []
        for what, node, getter, setter, values in (
                ('plant parameters', 'plant', self._plant_get, self._plant_set,
                 plant_values),
                ('free-phase gains', 'controller', self._controller_get,
                 self._controller_set, controller_values)):
            fixed = {name: v for name, v in values.items() if name in self._read_only}
            live = {name: v for name, v in values.items() if name not in self._read_only}
            if fixed:
                self._initial.append((what, node, getter, fixed))
            self._initial.append((what, node, setter, live))
        self._next_initial()

    def _check_read_only(self, what, node, client, fixed):
        names = list(fixed)

        def compare(response):
            found = {name: Parameter.from_parameter_msg(
                _Named(name, value)).value for name, value in
                zip(names, response.values)}
            wrong = [f'{name} is read-only on the {node}: it is {found[name]!r}, the '
                     f'scenario needs {fixed[name]!r} (start the {node} with it)'
                     for name in names if found[name] != fixed[name]]
            if wrong:
                self._end(1, f'{what} refused: ' + '; '.join(wrong), 0)
                return
            self._event(0, f'initial {what} (read-only, checked)', True,
                        ', '.join(f'{k} = {v!r}' for k, v in fixed.items()), defer=True)
            self._next_initial()
        self._call(client, GetParameters.Request(names=names), compare, 0)

    def _next_initial(self):
        if not self._initial:
            self._stage = _Stage.RUNNING
            self._start_timer.cancel()
            self._ready = True
            self._release_held()
            return
        what, node, client, values = self._initial.pop(0)
        if not values:
            self._next_initial()
            return
        if client in (self._plant_get, self._controller_get):
            self._check_read_only(what, node, client, values)
            return

        def done(response):
            result = response.result
            refused = [] if result.successful else [result.reason]
            summary = ', '.join(f'{k} = {v!r}' for k, v in values.items())
            if refused:
                self._end(1, f'{what} refused: ' + '; '.join(refused), 0)
                return
            self._event(0, f'initial {what}', True, summary, defer=True)
            self._next_initial()
        self._call(client, self._request(values), done, 0)

    # --- the loop -----------------------------------------------------------------------

    def _on_fault(self, msg):
        t_ns, events = contract.read_events(msg)
        for event in events:
            if event['level'] >= STOP_LEVEL:  # the plant takes no further step
                message = event['message']
                self._end(1, message if message.startswith('plant stopped') else
                          f'plant stopped: {message}', t_ns)

    def _release_held(self):
        while self._held and not self._busy and self.exit_code is None:
            self._on_state(self._held.popleft())

    def _publish_desired(self, t_ns):
        """Publish ``desired_tip`` stamped ``t_ns`` from the schedule's current phase."""
        x_d, x_d_dot, x_d_ddot = self.schedule.desired(t_ns * 1e-9)
        desired = codec.write_desired_tip(t_ns, x_d, x_d_dot, x_d_ddot)
        self._pub_desired.publish(desired)
        self._desired_ns = t_ns
        self._desired_msgs[t_ns] = desired
        while len(self._desired_msgs) > 1 + self._responder.depth:
            del self._desired_msgs[min(self._desired_msgs)]
        return desired

    def _on_wrench(self, data):
        try:
            state = codec.read_contact_wrench(data)
        except contract.ContractError as error:
            self._unreadable += 1
            if self._unreadable == 1:
                self.get_logger().error(f'{contract.CONTACT_WRENCH.name}: message refused: '
                                        f'{error} (further ones are dropped silently)')
            return
        self._on_state(state)

    def _on_state(self, state):
        """One plant state: ``(t_ns, force)`` of its ``contact_wrench``."""
        if self.exit_code is not None:
            return
        if not self._ready or self._busy:
            t_ns = state[0]
            waiting = self._awaiting_step
            if waiting is not None and t_ns > waiting[0] + self._answered_after_ns:
                # The plant stepped past the switch step: the controller has computed it.
                self._awaiting_step = None
                waiting[1]()
            self._held.append(state)
            return
        t_ns, force = state
        while self._deferred:
            self._publish_event(*self._deferred.pop(0))
        reply = self._responder.classify(t_ns)
        if reply is not Reply.NEW:
            if reply is Reply.RESEND:
                # The state was sent again: the controller may have lost (or, restarted,
                # never had) the desired_tip of this step; send it and the answer again.
                for message in (self._desired_msgs.get(t_ns), self._responder.resend(t_ns)):
                    if message is not None:
                        self._pub_desired.publish(message)
            return
        step = t_ns // self.schedule.step_ns
        if self.schedule.finished(step):
            self._end(0, f'duration {self.scenario.duration_s:g} s reached', t_ns)
            return
        if self.grid.is_control_instant(t_ns) and \
                (self._desired_ns is None or self._desired_ns < t_ns):
            # The first state (or the first after a reset): its own x_d, of the phase
            # decided so far.
            self._publish_desired(t_ns)
        actions = self.schedule.update(step, force)
        gains = [a for a in actions if a.what == contract.ScenarioEvent.CONTACT_GAINS]
        others = [a for a in actions if a.what != contract.ScenarioEvent.CONTACT_GAINS]

        def report_others():
            # After the gains, in the schedule's order (the batch engine reports the same).
            for action in others:
                self._event(t_ns, action.what, True, action.describe())
        if not gains:
            report_others()
            self._answer(t_ns, step)
            return
        self._busy = True
        action = gains[0]

        def switch():
            self._call(self._controller_set, self._request(action.parameters), done, t_ns)

        def done(response):
            self._busy = False
            result = response.result
            refused = [] if result.successful else [result.reason]
            if refused:
                self._event(t_ns, contract.ScenarioEvent.CONTACT_GAINS.value, False,
                            '; '.join(refused))
                self._end(1, f'switch at t = {action.time_s:.3f} s refused: '
                          + '; '.join(refused), t_ns)
                return
            self._event(t_ns, contract.ScenarioEvent.CONTACT_GAINS.value, True,
                        action.describe())
            report_others()
            self._answer(t_ns, step)
            # States that came meanwhile, in order; a re-sent state of this step is
            # answered again with the same desired_tip, as any re-sent state.
            self._release_held()
        # Pipelined: the switch applies from step k + 1. At a control instant the controller
        # computes step k on the old gains: the new ones are set once the plant has stepped
        # past k (it does so only on the command of step k), or past k + control.period with
        # a delay (only on the answer to the state of k).
        if self.grid.is_control_instant(t_ns):
            self._awaiting_step = (t_ns, switch)
        else:
            switch()

    def flush(self, timeout_s: float = 5.0) -> None:
        """Wait until every subscriber acknowledged what this node published.

        A reliable writer that is destroyed loses the samples not yet delivered; the bag
        recorder may still be working through its queue when the run ends.
        """
        from rclpy.duration import Duration
        for publisher in (self._pub_desired, self._pub_events):
            publisher.wait_for_all_acked(Duration(seconds=timeout_s))

    def _answer(self, t_ns, step):
        """Answer the state of ``step``: the ``desired_tip`` of the next step, if it needs one."""
        next_ns = t_ns + self.schedule.step_ns
        answer = None
        if self.grid.is_control_instant(next_ns) and not self.schedule.finished(step + 1):
            answer = self._publish_desired(next_ns)
        self._responder.record(t_ns, answer)


def _finish(node):
    """At the end of a run: every subscriber has what was published; say how it ended."""
    node.flush()
    print(f'scenario: {node.end_reason}', flush=True)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``scenario_node``: exits with the run's code (130 when interrupted)."""
    run_node(ScenarioNode, 'scenario', args, outcome=lambda node: node.exit_code,
             on_end=_finish, interrupted_code=130)


if __name__ == '__main__':
    main()

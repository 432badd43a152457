"""ROS 2 node ``impedance_controller``: the impedance controller on the contract.

The node converts messages and parameters to and from
:class:`~flexlink_impedance_controller.control.core.ControllerCore`, which owns the design and the
control law (the batch engine runs the same class).

Lockstep
--------
The command for the state stamped k (a control instant: a whole multiple of
``control.period``; states between control instants are ignored, the plant holds the command
over them) is computed only once the node holds the three state messages of step k that the
law reads (``modal_states``, ``tip_state``, ``contact_wrench``; ``joint_states`` carries
nothing the sliding-mode law uses, so the controller subscribes to it only for a law whose
``needs_hub_state`` is true) and the ``desired_tip``
stamped k (the scenario publishes it after the state of step k - 1, pipelined). It is
published on ``command`` with stamp k, together with ``controller_state``. When the plant
sends a state again (it does so when no command came), the node sends the same command again
rather than computing a second one, so the law's states advance exactly once per step. The
protocol is :mod:`flexlink_msgs_py.lockstep`'s
(:class:`~flexlink_msgs_py.lockstep.StepAssembler`,
:class:`~flexlink_msgs_py.lockstep.Responder`).

With ``control.delay_steps = 1`` the answer to the state of instant k is the command of
instant k + 1 (stamped k + ``control.period``, with the law's one-step prediction, see
:mod:`.sliding_mode`), and ``controller_state`` carries the same stamp. The plant then waits on the
answer to the state before its newest one, so the node keeps its last two answers for
resending.

Parameters
----------
The controller's table (``settings.CONTROLLER_NODE_SPECS``) and the own parameters of the
law that ``controller.law`` names (:mod:`.law_parameters`), each declared with a
``ParameterDescriptor`` (description with its unit, range, read-only flag). Changes are
validated in the on-set callback through the law's check (for the sliding-mode law: design,
C B, pole placement, sampled closed-loop stability at ``control.period`` in free motion and
against every ``validation.contact_stiffness``) and swapped in at the next control step
(bumplessly for the sliding-mode law).
"""

import time
from typing import Any

import numpy as np
from rclpy.node import Node

from flexlink_msgs_py import contract
from flexlink_msgs_py.ros import codec
from flexlink_msgs_py.ros.qos import qos_profile
from flexlink_msgs_py.ros.executors import run_node, take_waiting, wall_timer
from flexlink_msgs_py.lockstep import Reply, Responder, StepAssembler
from flexlink_msgs_py.params import LIFECYCLE_SPECS
from flexlink_msgs_py.ros.ros_params import check_startup_arguments, declare_specs, ParameterGuard

from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_impedance_controller.control.law_parameters import law_own_specs

__all__ = ['ControllerNode', 'main']

_INPUTS = ('modal_states', 'tip_state', 'contact_wrench', 'desired_tip')
#: Wall time an incomplete step may wait before the node says what is missing [s].
_WAIT_REPORT_S = 2.0


def _read_modal_states(data):
    """``modal_states`` as float64 arrays: the law's fast path takes arrays, not lists."""
    t_ns, q, q_dot = codec.read_modal_states(data)
    return t_ns, np.asarray(q, dtype=float), np.asarray(q_dot, dtype=float)


class ControllerNode(Node):
    """The controller node (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('impedance_controller', **kwargs)
        self.values = declare_specs(self, CONTROLLER_NODE_SPECS + LIFECYCLE_SPECS)
        # The chosen law's own parameters (read-only controller.law: known from here on).
        own = law_own_specs(self.values['controller.law'])
        self.values.update(declare_specs(self, own))
        check_startup_arguments(self)
        self.core = ControllerCore(self.values)
        for warning in self.core.warnings:
            self.get_logger().warning(warning)
        self._checked = None
        self._guard = ParameterGuard(CONTROLLER_NODE_SPECS + own + LIFECYCLE_SPECS,
                                     self.values, check=self._check)
        self.add_on_set_parameters_callback(self._guard)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        # A law that reads the hub angle and rate gets joint_states too.
        self._input_names = _INPUTS + (('joint_states',) if self.core.needs_hub_state else ())
        self._steps = StepAssembler(self._input_names)
        delay = self.values['control.delay_steps']
        #: The stamp of a command is that of the state it answers plus this lead [ns].
        self._lead_ns = delay * contract.seconds_to_ns(self.values['control.period'])
        self._responder = Responder(depth=1 + delay)
        codec.prepare(self.values['plant.modes'])
        qos = qos_profile()
        self._pub_command = self.create_publisher(contract.COMMAND.python_class,
                                                  contract.COMMAND.name, qos)
        self._pub_state = self.create_publisher(contract.CONTROLLER_STATE.python_class,
                                                contract.CONTROLLER_STATE.name, qos)
        readers = {'modal_states': (contract.MODAL_STATES, _read_modal_states),
                   'tip_state': (contract.TIP_STATE, codec.read_tip_state),
                   'contact_wrench': (contract.CONTACT_WRENCH, codec.read_contact_wrench),
                   'desired_tip': (contract.DESIRED_TIP, codec.read_desired_tip)}
        if self.core.needs_hub_state:
            readers['joint_states'] = (contract.JOINT_STATES, codec.read_joint_states)
        # Raw subscriptions read by the codec. Whichever input wakes the node, its callback
        # takes every input waiting on all four (one wake-up per step when they came
        # together); the executor's events for the ones taken find nothing.
        self._inputs = []
        for key, (topic, reader) in readers.items():
            receive = self._receiver(key, reader)
            subscription = self.create_subscription(topic.python_class, topic.name,
                                                    self._drainer(receive), qos, raw=True)
            self._inputs.append((subscription, receive))
        self._reported: set[str] = set()
        self._bad_inputs = 0
        wall_timer(self, 0.5, self._watchdog)
        self._waiting_since = time.monotonic()
        # The scenario does not answer the last state of a run; once it reports the end,
        # that state waiting for its desired_tip is no reason for a warning.
        self._run_ended = False
        self.create_subscription(contract.SCENARIO_EVENTS.python_class,
                                 contract.SCENARIO_EVENTS.name, self._on_scenario_event, qos)
        self._faults_logged = 0
        self.get_logger().info(self.core.describe())

    # --- parameters ---------------------------------------------------------------------

    def _check(self, values):
        self._checked = (values, self.core.validate(values))

    def _on_parameters_set(self, parameters):
        values = self._guard.candidate(parameters)
        checked = None
        if self._checked is not None and self._checked[0] == values:
            checked = self._checked[1]
        self.values.update(values)
        self.core.stage(self.values, checked)
        self._checked = None
        names = ', '.join(f'{p.name} = {p.value!r}' for p in parameters)
        self.get_logger().info(f'accepted {names}; new design from the next control step')
        for warning in (checked[2] if checked else []):
            self.get_logger().warning(f'accepted with a warning (validation.strict is '
                                      f'false): {warning}')

    # --- inputs -------------------------------------------------------------------------

    def _drainer(self, receive):
        inputs = self._inputs

        def on_input(data):
            receive(data)
            for subscription, receive_other in inputs:
                for data, _ in take_waiting(subscription):
                    receive_other(data)
        return on_input

    def _receiver(self, key, reader):
        is_control_instant = self.core.is_control_instant
        steps, responder = self._steps, self._responder
        monotonic = time.monotonic
        resend_on = key == contract.CONTACT_WRENCH.name

        def receive(msg):
            try:
                decoded = reader(msg)
            except (ValueError, IndexError) as error:
                self._bad_inputs += 1
                if self._bad_inputs == 1:
                    self.get_logger().error(f'{key}: message refused: {error}')
                return
            t_ns = decoded[0]
            if not is_control_instant(t_ns):
                return  # the plant holds the command between control instants
            reply = responder.classify(t_ns)
            if reply is not Reply.NEW:
                answer = responder.resend(t_ns)
                if resend_on and answer is not None:
                    # The plant sent this state again: it may have lost our command.
                    self._pub_command.publish(codec.write_command(*answer))
                return
            entry = steps.add(t_ns, key, decoded, monotonic())
            if entry is not None:
                self._answer(t_ns, entry)
        return receive

    def _answer(self, t_ns, entry):
        _, q, q_dot = entry['modal_states']
        _, x, x_dot = entry['tip_state']
        _, force = entry['contact_wrench']
        _, x_d, x_d_dot, x_d_ddot = entry['desired_tip']
        theta = theta_dot = float('nan')
        if 'joint_states' in entry:
            _, theta, theta_dot, _ = entry['joint_states']
        try:
            u = self.core.compute(x, x_dot, q, q_dot, force, x_d, x_d_dot, x_d_ddot, theta,
                                  theta_dot)
        except (ValueError, DesignError) as error:
            self.get_logger().error(f'no command for t = {t_ns * 1e-9:.6f} s: {error}')
            return
        if self.core.faults != self._faults_logged:
            # The NaN goes out: the plant's gate holds the last valid command and counts it.
            if not self._faults_logged:
                self.get_logger().error(f'no valid command for t = {t_ns * 1e-9:.6f} s: '
                                        f'{self.core.last_fault} (the plant holds the last '
                                        'valid command; further faults are counted)')
            self._faults_logged = self.core.faults
        stamp = t_ns + self._lead_ns
        self._pub_command.publish(codec.write_command(stamp, u))
        self._pub_state.publish(codec.write_controller_state(stamp,
                                                             self.core.controller_state()))
        self._responder.record(t_ns, (stamp, u))
        self._waiting_since = time.monotonic()

    def _on_scenario_event(self, msg):
        if any(event.get('what') == contract.ScenarioEvent.END
               for event in contract.read_events(msg)[1]):
            self._run_ended = True

    def end_code(self) -> int | None:
        """0 once the scenario reported the end (with ``run.exit_on_end``), else None."""
        if not (self._run_ended and self.values['run.exit_on_end']):
            return None
        from rclpy.duration import Duration
        for publisher in (self._pub_command, self._pub_state):
            publisher.wait_for_all_acked(Duration(seconds=2.0))
        return 0

    def _watchdog(self):
        if self._run_ended:
            return
        now = time.monotonic()
        oldest = self._steps.oldest()
        if oldest is None:
            if self._responder.answered_ns is None and now - self._waiting_since > \
                    _WAIT_REPORT_S and 'first' not in self._reported:
                self._reported.add('first')
                self.get_logger().info('waiting for the first complete state (no '
                                       f'{", ".join(self._input_names)} received yet)')
            return
        stamp, first_seen = oldest
        if now - first_seen < _WAIT_REPORT_S:
            return
        missing = self._steps.missing(stamp)
        newer = self._steps.overtaken(stamp)
        report = (missing, newer)
        if report in self._reported:
            return
        self._reported.add(report)
        message = (f'step t = {stamp * 1e-9:.6f} s incomplete for '
                   f'{now - first_seen:.1f} s: missing {", ".join(missing)}')
        if newer:
            message += f' (newer {", ".join(newer)} arrived: the missing ones are stale)'
        self.get_logger().warning(message + '; no command is sent on invented input')


def main(args: list[str] | None = None) -> None:
    """Entry point of ``controller_node`` (``ros2 run flexlink_impedance_controller ...``).

    Exits 2 with one line naming the parameter (and the parameter file) when the initial
    parameters or the design they give are refused, 0 on SIGINT / SIGTERM.
    """
    run_node(ControllerNode, 'impedance_controller', args, outcome=ControllerNode.end_code)


if __name__ == '__main__':
    main()

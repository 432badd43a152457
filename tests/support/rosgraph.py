"""Launch-free helpers for tests that start flexlink nodes as processes.

The one test driver: the test process itself is an rclpy participant (:class:`RosGraph`)
that can publish, subscribe and call parameter services; node processes are started with
:meth:`RosGraph.start` and always stopped by :meth:`RosGraph.close` (SIGINT, then SIGKILL
after a grace period), by the supervision ``flexlink run`` uses
(:class:`flexlink_impedance_controller.nodes.graph.NodeProcesses`). The ROS domain is the
session's (``tests/conftest.py``); no test changes it.
"""

import os
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically

from flexlink_impedance_controller.nodes.graph import executable, NodeProcesses
from flexlink_msgs_py.services import RETRY_AFTER_S, RetriedCall

__all__ = ['REPO', 'RosGraph', 'call_service', 'executable', 'wait_for']

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def wait_for(condition, what, timeout=60.0, process=None, poll_s=0.005):
    """Return as soon as ``condition()`` holds; fail when ``process`` ends first or at ``timeout``.

    Parameters
    ----------
    condition : callable
        No arguments; true once the awaited state is reached.
    what : str
        The awaited state, for the failure message.
    timeout : float
        [s] of wall time.
    process : subprocess.Popen, optional
        The process that brings the state about: its end fails the wait at once.
    poll_s : float
        [s] between two checks.
    """
    deadline = time.monotonic() + timeout
    while not condition():
        if process is not None and process.poll() is not None:
            raise AssertionError(f'{what}: the process ended (exit {process.returncode}) first')
        if time.monotonic() >= deadline:
            raise AssertionError(f'{what}: not within {timeout:g} s')
        time.sleep(poll_s)


def call_service(node, spin_until, service_type, service, request, timeout):
    """Call ``service`` from ``node`` as the nodes do (:class:`RetriedCall`); return the response.

    The request is sent again when its response does not come within a second: a server
    that has not yet discovered the client's response reader drops the response
    (flexlink_msgs_py/services.py).

    Parameters
    ----------
    spin_until : callable
        ``spin_until(predicate, timeout) -> bool``, spinning the executor ``node`` is in.
    timeout : float
        [s] of wall time for the service to appear, and again for the response.
    """
    client = node.create_client(service_type, service)
    try:
        if not spin_until(client.service_is_ready, timeout):
            raise TimeoutError(f'{service} not available')
        responses = []
        call = RetriedCall(client, request, responses.append,
                           attempts=max(1, int(timeout / RETRY_AFTER_S)))
        if not spin_until(call.poll, timeout + RETRY_AFTER_S) or not responses:
            raise TimeoutError(call.failure or f'{service} did not answer')
        return responses[0]
    finally:
        node.destroy_client(client)


class RosGraph:
    """One rclpy context for the test, plus the node processes it started."""

    def __init__(self, name='test_driver'):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.nodes = NodeProcesses(grace_s=10.0)

    @property
    def processes(self):
        """The processes started, in order."""
        return list(self.nodes.processes.values())

    def start(self, exe, *ros_args, log=None):
        """Start an executable with ``--ros-args`` arguments; return the Popen."""
        return self.nodes.start(exe, *ros_args, log=log)

    def spin_until(self, predicate, timeout=60.0):
        """Spin until ``predicate()`` is true; return whether it became true."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def _call(self, service_type, service, request, timeout):
        """Call ``service``, spinning the test's executor; return the response."""
        return call_service(self.node, self.spin_until, service_type, service, request,
                            timeout)

    @staticmethod
    def _parameters(values):
        return [Parameter(name, value=value).to_parameter_msg() for name, value in values.items()]

    def set_parameters(self, node_name, values, timeout=30.0):
        """Call ``<node>/set_parameters`` as ``ros2 param set`` does; return the results."""
        request = SetParameters.Request(parameters=self._parameters(values))
        return self._call(SetParameters, f'{node_name}/set_parameters', request,
                          timeout).results

    def set_parameters_atomically(self, node_name, values, timeout=30.0):
        """Call ``<node>/set_parameters_atomically``; return the one result."""
        request = SetParametersAtomically.Request(parameters=self._parameters(values))
        return self._call(SetParametersAtomically, f'{node_name}/set_parameters_atomically',
                          request, timeout).result

    def get_parameters(self, node_name, names, timeout=30.0):
        """Call ``<node>/get_parameters``; return a dict of plain values."""
        response = self._call(GetParameters, f'{node_name}/get_parameters',
                              GetParameters.Request(names=list(names)), timeout)
        return {name: Parameter.from_parameter_msg(
            type('P', (), {'name': name, 'value': value})()).value
            for name, value in zip(names, response.values)}

    def close(self):
        """Stop every started process and shut the test's context down."""
        self.nodes.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

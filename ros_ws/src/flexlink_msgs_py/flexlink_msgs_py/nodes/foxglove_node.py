"""``foxglove_server``: a running graph's topics served to Foxglove over its WebSocket protocol.

The node subscribes raw to every topic of ``contract.RECORDED_TOPICS`` in its namespace (the
recorder's QoS: reliable, keep-last ``contract.QOS_DEPTH``, so it sees what the bag gets) and
forwards the CDR bytes untouched to a :class:`~flexlink_msgs_py.foxglove.stream.FoxgloveStream`;
the subscription callbacks only append to its bounded queue, so the node keeps up with the graph
whatever its clients do, and it never publishes anything the graph reads. Dropped frames (a full
queue) are counted and logged every few seconds while they grow, and at the end.

Run: ``foxglove_server --ros-args [-p host:=127.0.0.1] [-p port:=8765] [-r __ns:=/arm1]``
(``ros2 run flexlink_msgs_py foxglove_server`` on a full ROS 2 install), or
``flexlink watch --foxglove``. SIGINT / SIGTERM stop it (exit 0).
"""

import logging
from typing import Any, Callable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from flexlink_msgs_py import contract
from flexlink_msgs_py.errors import InputError
from flexlink_msgs_py.ros.executors import run_node, wall_timer
from flexlink_msgs_py.foxglove.defaults import DEFAULT_HOST, DEFAULT_PORT
from flexlink_msgs_py.foxglove.stream import (
    CLIENT_BACKLOG, check_port, contract_channels, FoxgloveStream, host_warning, QUEUE_FRAMES)
from flexlink_msgs_py.ros.qos import qos_profile
from flexlink_msgs_py.ros.ros_params import check_startup_arguments

__all__ = ['FoxgloveNode', 'main', 'REPORT_PERIOD_S']

#: Wall time between two reports of newly dropped frames [s].
REPORT_PERIOD_S = 5.0


class FoxgloveNode(Node):
    """Node ``foxglove_server``; see the module docstring.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node`.

    Attributes
    ----------
    stream : FoxgloveStream
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('foxglove_server', **kwargs)
        self.stream: FoxgloveStream | None = None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.declare_parameter('host', DEFAULT_HOST, ParameterDescriptor(
            description='address the WebSocket server binds; anything but loopback is served '
                        'to every machine that reaches it, without authentication',
            read_only=True))
        self.declare_parameter('port', DEFAULT_PORT, ParameterDescriptor(
            description='TCP port of the WebSocket server, 0 = any free port [-]',
            read_only=True))
        self.declare_parameter('queue_frames', QUEUE_FRAMES, ParameterDescriptor(
            description='frames queued between the subscriptions and the server; the oldest '
                        'is dropped (and counted) past it [-] (> 0)', read_only=True))
        self.declare_parameter('client_backlog', CLIENT_BACKLOG, ParameterDescriptor(
            description='messages buffered per client; a client that does not read loses '
                        'its oldest [-] (> 0)', read_only=True))
        check_startup_arguments(self)
        host = self.get_parameter('host').value
        warning = host_warning(host)
        if warning:
            self.get_logger().warning(warning)
        qos = qos_profile()
        self._subs = {}
        names = {}
        for topic in contract.RECORDED_TOPICS:
            subscription = self.create_subscription(
                topic.python_class, topic.name, self._callback(topic.name), qos, raw=True)
            self._subs[topic.name] = subscription
            names[topic.name] = subscription.topic_name
        self._names = names
        self.stream = FoxgloveStream(
            contract_channels(self.get_namespace(), names), host,
            self.get_parameter('port').value, name=f'flexlink {self.get_namespace()}',
            queue_frames=self.get_parameter('queue_frames').value,
            backlog=self.get_parameter('client_backlog').value, log=self._log)
        self._reported_drops = 0
        self._timer = wall_timer(self, REPORT_PERIOD_S, self._report)
        self.get_logger().info(f'serving {len(names)} topics on {self.stream.url} '
                               f'(Foxglove WebSocket protocol)')

    def _log(self, level: int, text: str) -> None:
        # one call per severity: rclpy refuses a call site whose severity changes
        logger = self.get_logger()
        if level >= logging.ERROR:
            logger.error(text)
        elif level >= logging.WARNING:
            logger.warning(text)
        else:
            logger.info(text)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        result = SetParametersResult(successful=True)
        for param in params:
            value = param.value
            try:
                if param.name == 'port':
                    check_port(value)
                elif param.name == 'host':
                    host_warning(value)
                elif param.name in ('queue_frames', 'client_backlog') and not (
                        isinstance(value, int) and not isinstance(value, bool) and value > 0):
                    raise InputError(f'{param.name} {value!r} refused: must be an integer > 0')
            except InputError as error:
                result.successful = False
                result.reason = str(error)
        return result

    def _callback(self, name: str) -> Callable[[bytes], None]:
        def on_message(data: bytes) -> None:
            stream = self.stream
            if stream is not None:  # None until the server is up
                stream.publish(self._names[name], data)
        return on_message

    def _report(self) -> None:
        dropped = self.stream.queue.dropped  # type: ignore[union-attr]  # timer after start
        if dropped > self._reported_drops:
            self.get_logger().warning(
                f'{dropped - self._reported_drops} frames dropped in the last '
                f'{REPORT_PERIOD_S:g} s (the server did not keep up); {dropped} in all')
            self._reported_drops = dropped

    def close_stream(self) -> None:
        """Stop the server (idempotent) and log the counts once."""
        if self.stream is not None and not self.stream.queue.closed:
            self.stream.close()
            stats = self.stream.stats()
            self.get_logger().info(
                f'served {stats["forwarded"]} of {stats["received"]} messages, '
                f'{stats["dropped"]} dropped (queue full)')

    def destroy_node(self) -> None:
        """Stop the server, then destroy the node."""
        self.close_stream()
        return super().destroy_node()  # type: ignore[no-any-return]  # rclpy: unannotated


def main(args: list[str] | None = None) -> int:
    """Console script ``foxglove_server`` (:func:`~flexlink_msgs_py.ros.executors.run_node`)."""
    run_node(FoxgloveNode, 'foxglove_server', args, cleanup=FoxgloveNode.close_stream)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

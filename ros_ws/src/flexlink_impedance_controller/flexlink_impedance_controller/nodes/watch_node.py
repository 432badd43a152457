"""The ROS side of ``flexlink watch``: raw subscriptions feeding the live view's queue.

:class:`WatchNode` subscribes raw to the topics of :data:`~.live_view.WATCHED_TOPICS` in its
namespace (reliable, keep-last ``contract.QOS_DEPTH``, as the recorder); each callback only
appends the CDR bytes to a bounded :class:`~flexlink_msgs_py.foxglove.stream.FrameQueue`
(the oldest dropped and counted when full). Decoding and drawing happen elsewhere, at a few
hertz: the node keeps up with the graph and publishes nothing the graph reads.
"""

import contextlib
import threading
from typing import Any, Callable, Iterator

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from flexlink_msgs_py.foxglove.stream import FrameQueue
from flexlink_msgs_py.nodes.foxglove_node import FoxgloveNode
from flexlink_msgs_py.ros.executors import make_executor
from flexlink_msgs_py.ros.qos import qos_profile
from flexlink_msgs_py.ros.ros_params import check_startup_arguments

from flexlink_impedance_controller.analysis.live_view import WATCHED_TOPICS

__all__ = ['WatchNode', 'QUEUE_FRAMES', 'watch_context', 'serve_foxglove', 'watching']

#: Frames held between two redraws (a 1 kHz graph at 4 Hz: 1000 per topic).
QUEUE_FRAMES = 50_000


class WatchNode(Node):
    """Node ``flexlink_watch``; see the module docstring.

    Attributes
    ----------
    frames : FrameQueue
        ``(contract topic name, CDR bytes)`` in arrival order.
    """

    def __init__(self, queue_frames: int = QUEUE_FRAMES, **kwargs: Any) -> None:
        """Subscribe; the start-up arguments are checked as every node's are.

        Raises
        ------
        flexlink_msgs_py.paramfile.ParameterFileError
            A parameter given to it (``--ros-args -p``, a file's section).
        """
        super().__init__('flexlink_watch', **kwargs)
        check_startup_arguments(self)  # it declares none: a parameter for it is a mistake
        self.frames = FrameQueue(queue_frames)
        qos = qos_profile()
        self._subs: list[Any] = []
        for topic in WATCHED_TOPICS:
            self._subs.append(self.create_subscription(
                topic.python_class, topic.name, self._callback(topic.name), qos, raw=True))

    @property
    def topic_names(self) -> list[str]:
        """The resolved names of the watched topics."""
        return [s.topic_name for s in self._subs]

    def publisher_count(self) -> int:
        """How many publishers the graph has on the watched topics now (0: none, or gone)."""
        return sum(self.count_publishers(name) for name in self.topic_names)

    def _callback(self, name):
        put = self.frames.put

        def on_message(data):
            put((name, data))
        return on_message


@contextlib.contextmanager
def watch_context(domain: int) -> Iterator[rclpy.context.Context]:
    """An rclpy context of ROS domain ``domain`` for the watcher (no signal handlers: the
    command handles SIGINT itself), shut down on leaving."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def serve_foxglove(context: rclpy.context.Context, namespace: str, host: str, port: int,
                   on_ready: Callable[[str], object]) -> None:
    """Serve the graph of ``namespace`` to Foxglove until interrupted.

    ``on_ready(url)`` is called once the server listens. Raises
    :class:`~flexlink_msgs_py.errors.InputError` when the node refuses its parameters.
    """
    node = FoxgloveNode(context=context, namespace=namespace, parameter_overrides=[
        Parameter('host', value=host), Parameter('port', value=port)])
    executor = make_executor(context)
    executor.add_node(node)
    on_ready(node.stream.url)  # type: ignore[union-attr]  # the node started its server
    never = Future()
    try:
        while True:
            executor.spin_until_future_complete(never, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.close_stream()
        executor.shutdown()
        node.destroy_node()


@contextlib.contextmanager
def watching(context: rclpy.context.Context, namespace: str) -> Iterator['WatchNode']:
    """A :class:`WatchNode` spun on its own thread while the block runs; yields the node."""
    node = WatchNode(context=context, namespace=namespace)
    executor = make_executor(context)
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.1)
    spinner = threading.Thread(target=spin, name='watch-executor', daemon=True)
    spinner.start()
    try:
        yield node
    finally:
        stop.set()
        spinner.join(2.0)
        executor.shutdown()
        node.destroy_node()

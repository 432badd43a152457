"""The ROS side of ``flexlink watch``: raw subscriptions feeding the live view's queue.

:class:`WatchNode` subscribes raw to the topics of :data:`~.watch.WATCHED_TOPICS` in its
namespace (reliable, keep-last ``contract.QOS_DEPTH``, as the recorder); each callback only
appends the CDR bytes to a bounded :class:`~flexlink_msgs_py.foxglove_stream.FrameQueue`
(the oldest dropped and counted when full). Decoding and drawing happen elsewhere, at a few
hertz: the node keeps up with the graph and publishes nothing the graph reads.
"""

from rclpy.node import Node

from flexlink_msgs_py.foxglove_stream import FrameQueue
from flexlink_msgs_py.qos import qos_profile
from flexlink_msgs_py.ros_params import check_startup_arguments

from .watch import WATCHED_TOPICS

__all__ = ['WatchNode', 'QUEUE_FRAMES']

#: Frames held between two redraws (a 1 kHz graph at 4 Hz: 1000 per topic).
QUEUE_FRAMES = 50_000


class WatchNode(Node):
    """Node ``flexlink_watch``; see the module docstring.

    Attributes
    ----------
    frames : FrameQueue
        ``(contract topic name, CDR bytes)`` in arrival order.
    """

    def __init__(self, queue_frames=QUEUE_FRAMES, **kwargs):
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
        self._subs = []
        for topic in WATCHED_TOPICS:
            self._subs.append(self.create_subscription(
                topic.python_class, topic.name, self._callback(topic.name), qos, raw=True))

    @property
    def topic_names(self):
        """The resolved names of the watched topics."""
        return [s.topic_name for s in self._subs]

    def _callback(self, name):
        put = self.frames.put

        def on_message(data):
            put((name, data))
        return on_message

"""``bag_player``: republishes a flexlink bag on its topics, ``/clock`` included.

Messages are published as the recorded serialized bytes (rclpy ``Publisher.publish`` accepts
``bytes``), on the recorded names (relative, so a namespace applies) with the contract QoS,
paced by their log time divided by ``rate``.

Run: ``bag_player --ros-args -p bag:=run1 [-p rate:=1.0] [-p loop:=false]
[-p start_offset:=0.0]``.
"""

import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult

from . import bag, contract
from .qos import qos_profile

__all__ = ['PlayerNode', 'main']


class PlayerNode(Node):
    """Node ``bag_player``; call :meth:`play` to run one pass (or forever with ``loop``)."""

    def __init__(self, **kwargs):
        super().__init__('bag_player', **kwargs)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.declare_parameter('bag', '', ParameterDescriptor(
            description='bag directory to play (required)', read_only=True))
        self.declare_parameter('rate', 1.0, ParameterDescriptor(
            description='playback speed, 1.0 = real time, 0 = as fast as possible [-]'))
        self.declare_parameter('loop', False, ParameterDescriptor(
            description='restart at the end instead of exiting'))
        self.declare_parameter('start_offset', 0.0, ParameterDescriptor(
            description='skip this much log time from the bag start [s] (>= 0)'))
        self.declare_parameter('wait_for_subscribers', 0.0, ParameterDescriptor(
            description='before playing, wait up to this long until every topic has a '
                        'matched subscriber, then play anyway [s, wall] (0 = do not wait)',
            read_only=True))
        self.path = self.get_parameter('bag').value
        if not self.path:
            raise ValueError('parameter bag (bag directory) is required')
        self.info = bag.bag_info(self.path)
        qos = qos_profile()
        known = {t.name: t for t in contract.TOPICS}
        self.pubs = {}
        for name, topic in self.info['topics'].items():
            cls = known[name].python_class if name in known else contract.Topic(
                name, topic['type']).python_class
            self.pubs[name] = self.create_publisher(cls, name, qos)

    def _on_set_parameters(self, params):
        result = SetParametersResult(successful=True)
        for param in params:
            value = param.value
            if param.name in ('rate', 'start_offset', 'wait_for_subscribers') and not (
                    isinstance(value, float) and value >= 0):
                result.successful = False
                result.reason = f'{param.name} {value!r} refused: must be a float >= 0'
        return result

    def _wait_subscribers(self):
        timeout = self.get_parameter('wait_for_subscribers').value
        deadline = time.monotonic() + timeout
        while timeout > 0 and time.monotonic() < deadline and rclpy.ok(context=self.context):
            if all(p.get_subscription_count() for p in self.pubs.values()):
                return
            time.sleep(0.05)

    def play(self):
        """Play the bag once, or repeatedly when ``loop`` is true; returns messages published."""
        self._wait_subscribers()
        published = 0
        while rclpy.ok(context=self.context):
            published += self._play_once()
            if not self.get_parameter('loop').value:
                break
        # A reliable writer destroyed at exit loses what its readers have not yet taken.
        from rclpy.duration import Duration
        for publisher in self.pubs.values():
            publisher.wait_for_all_acked(Duration(seconds=5.0))
        return published

    def _play_once(self):
        start_ns = self.info['start_ns'] + contract.seconds_to_ns(
            self.get_parameter('start_offset').value)
        wall0 = None
        first = None
        count = 0
        for topic, _, t_ns, data in bag.iter_raw(self.path):
            if not rclpy.ok(context=self.context):
                break
            if t_ns < start_ns or topic not in self.pubs:
                continue
            rate = self.get_parameter('rate').value
            if wall0 is None:
                wall0, first = time.monotonic(), t_ns
            elif rate > 0:
                delay = wall0 + (t_ns - first) * 1e-9 / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            self.pubs[topic].publish(data)
            count += 1
        return count


def main(args=None):
    """Console script ``bag_player``: exits 0 at the end of the bag (unless ``loop``)."""
    rclpy.init(args=args)
    try:
        node = PlayerNode()
    except Exception as exc:  # noqa: B902 - report any configuration error and exit 2
        print(f'bag_player: {exc}', flush=True)
        rclpy.try_shutdown()
        return 2
    try:
        count = node.play()
        node.get_logger().info(f'published {count} messages')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

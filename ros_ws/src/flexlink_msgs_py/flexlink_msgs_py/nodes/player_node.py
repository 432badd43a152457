"""``bag_player``: republishes a flexlink bag on its topics, the clock topic included.

Messages are published as the recorded serialized bytes (rclpy ``Publisher.publish`` accepts
``bytes``) with the contract QoS, on the names stored in the bag, as ``ros2 bag play`` does:
fully qualified in bags of the current recorder (``/joint_states``, ``/arm1/joint_states``;
remap them with ``--ros-args -r /joint_states:=/other``), relative in older bags (then the
player's namespace applies). Messages are paced by their simulated time (their header
stamps; a message without one keeps the pace of the stamp before it) divided by ``rate``, so
``rate`` 1 plays the run as long as it was simulated; ``pace:=recorded`` paces them by their
log time instead (how the run was recorded: a graph slower than real time recorded 5 s
simulated in 14 s).

Playback is driven by a timer on the steady clock (never by the clock topic it publishes):
each tick publishes what is due, so the executor keeps answering parameter and service
requests while the bag plays. SIGINT / SIGTERM at any moment end the process with exit code
0; a tick that finds the context shut down by the signal stops quietly.

Run: ``bag_player --ros-args -p bag:=run1 [-p rate:=1.0] [-p pace:=simulated|recorded]
[-p loop:=false] [-p start_offset:=0.0] [-p wait_for_subscribers:=0.0]``. Exits 0 at the end
of the bag (unless ``loop``), 2 when the bag or a parameter is refused.
"""

import time
from typing import Any, Generator

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag
from flexlink_msgs_py.ros.executors import run_node
from flexlink_msgs_py.ros.qos import qos_profile
from flexlink_msgs_py.ros.ros_params import check_startup_arguments

__all__ = ['PlayerNode', 'main', 'TICK_S', 'BATCH']

#: Playback timer period [s, steady clock]: the pacing resolution at ``rate`` > 0.
TICK_S = 0.001
#: Most messages published in one tick (``rate`` = 0 plays in batches of this size).
BATCH = 500
#: Wall time [s] the player waits at the end for its readers to acknowledge every message.
ACK_TIMEOUT_S = 5.0


class PlayerNode(Node):
    """Node ``bag_player``; see the module docstring.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node`.

    Attributes
    ----------
    published : int
        Messages published so far (all passes).
    finished : bool
        True once the last pass ended and the readers acknowledged (or the wait timed out).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('bag_player', **kwargs)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.declare_parameter('bag', '', ParameterDescriptor(
            description='bag directory to play (required)', read_only=True))
        self.declare_parameter('rate', 1.0, ParameterDescriptor(
            description='playback speed, 1.0 = the pace of the time played by (pace), 0 = as '
                        'fast as possible [-]'))
        self.declare_parameter('pace', bag.Pace.SIMULATED.value, ParameterDescriptor(
            description='the time played by: simulated (header stamps) or recorded (log '
                        'times)', read_only=True))
        self.declare_parameter('loop', False, ParameterDescriptor(
            description='restart at the end instead of exiting'))
        self.declare_parameter('start_offset', 0.0, ParameterDescriptor(
            description='skip this much of the time played by from the first message [s] '
                        '(>= 0)'))
        self.declare_parameter('wait_for_subscribers', 0.0, ParameterDescriptor(
            description='before playing, wait up to this long until every topic has a '
                        'matched subscriber, then play anyway [s, wall] (0 = do not wait)',
            read_only=True))
        check_startup_arguments(self)
        pace = self.get_parameter('pace').value
        if pace not in [p.value for p in bag.Pace]:
            raise ValueError(f'pace {pace!r} refused: must be one of '
                             f'{", ".join(p.value for p in bag.Pace)}')
        self.pace = bag.Pace(pace)
        self.path = self.get_parameter('bag').value
        if not self.path:
            raise ValueError('parameter bag (bag directory) is required')
        try:
            self.info = bag.bag_info(self.path)
        except (OSError, KeyError, TypeError) as error:
            raise ValueError(f'bag {self.path!r} refused: no readable metadata.yaml '
                             f'({error})') from None
        qos = qos_profile()
        self.pubs = {}
        for name, topic in self.info['topics'].items():
            known = bag.contract_topic(name)
            cls = (known.python_class if known is not None and known.msgtype == topic['type']
                   else contract.Topic(name, topic['type']).python_class)
            self.pubs[name] = self.create_publisher(cls, name, qos)
        self._stamped = {name: bag.is_stamped(topic['type'])
                         for name, topic in self.info['topics'].items()}
        self._playback = bag.PlaybackClock(self._stamped, self.pace)
        self._origin: int | None = None
        self.published = 0
        self.finished = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._messages: Generator[tuple[str, str, int, bytes], None, None] | None = None
        self._pending: tuple[str, int | None, bytes] | None = None
        self._wall0: float | None = None
        self._first: int | None = None
        self._wait_until = time.monotonic() + self.get_parameter('wait_for_subscribers').value
        self._ack_until: float | None = None
        self._timer = self.create_timer(TICK_S, self._on_tick, clock=self._steady)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        result = SetParametersResult(successful=True)
        for param in params:
            value = param.value
            if param.name in ('rate', 'start_offset', 'wait_for_subscribers') and not (
                    isinstance(value, float) and value >= 0):
                result.successful = False
                result.reason = f'{param.name} {value!r} refused: must be a float >= 0'
        return result

    def _on_tick(self) -> None:
        try:
            self._tick()
        except Exception:  # noqa: B902 - see below
            if self.context.ok():
                raise
            # SIGINT / SIGTERM shut the context down while this tick was publishing: stop.
            self._timer.cancel()

    def _start_pass(self) -> None:
        self._close_pass()
        self._messages = bag.iter_raw(self.path)
        self._pending = None
        self._wall0 = self._first = None
        self._playback = bag.PlaybackClock(self._stamped, self.pace)
        self._origin = None

    def _close_pass(self) -> None:
        if self._messages is not None:
            self._messages.close()
            self._messages = None

    def _next(self) -> tuple[str, int | None, bytes] | None:
        """The next message of this pass at or after the start offset, or None at the end:
        ``(topic, play time [ns] or None, data)``."""
        offset_ns = contract.seconds_to_ns(self.get_parameter('start_offset').value)
        for topic, _, t_ns, data in self._messages:  # type: ignore[union-attr]  # a pass runs
            if topic not in self.pubs:
                continue
            at = self._playback.time_ns(topic, t_ns, data)
            if self._origin is None and at is not None:
                self._origin = at
            # (the origin is set once a message has a play time)
            if offset_ns and (at is None or self._origin is None
                              or at - self._origin < offset_ns):
                continue
            return topic, at, data
        return None

    def _tick(self) -> None:
        if self.finished:
            return
        if self._ack_until is not None:
            self._finish()
            return
        if self._messages is None:
            if time.monotonic() < self._wait_until and not all(
                    p.get_subscription_count() for p in self.pubs.values()):
                return
            self._start_pass()
        rate = self.get_parameter('rate').value
        for _ in range(BATCH):
            if self._pending is None:
                self._pending = self._next()
                if self._pending is None:
                    self._end_of_pass()
                    return
            topic, t_ns, data = self._pending
            if t_ns is None:
                pass  # before the first stamp: at once
            elif self._wall0 is None:
                self._wall0, self._first = time.monotonic(), t_ns
            elif rate > 0 and time.monotonic() < \
                    self._wall0 + (t_ns - self._first) * 1e-9 / rate:  # type: ignore[operator]
                return
            self.pubs[topic].publish(data)
            self.published += 1
            self._pending = None

    def _end_of_pass(self) -> None:
        if self.get_parameter('loop').value:
            self._start_pass()
            return
        self._close_pass()
        self._ack_until = time.monotonic() + ACK_TIMEOUT_S
        self._finish()

    def _finish(self) -> None:
        # A reliable writer destroyed at exit loses what its readers have not yet taken.
        acked = all(p.wait_for_all_acked(Duration(seconds=0)) for p in self.pubs.values())
        if acked or time.monotonic() >= self._ack_until:  # type: ignore[operator]  # set
            self.finished = True
            self._timer.cancel()
            self.get_logger().info(f'published {self.published} messages')
            self.context.try_shutdown()

    def destroy_node(self) -> None:
        """Close the bag reader, then destroy the node."""
        self._close_pass()
        return super().destroy_node()  # type: ignore[no-any-return]  # rclpy: unannotated


def main(args: list[str] | None = None) -> int:
    """Console script ``bag_player``: exits 0 at the end of the bag (unless ``loop``)."""
    run_node(PlayerNode, 'bag_player', args)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

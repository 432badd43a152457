"""``bag_recorder``: records every topic of ``contract.RECORDED_TOPICS`` into a crash-safe bag.

Subscriptions are raw (the serialized CDR bytes go to disk untouched), reliable, volatile,
keep-last ``contract.QOS_DEPTH``: the recorder never drops as long as it stays within
``QOS_DEPTH`` messages of the publishers. The plant's flow control (``sync.recorder_window``)
bounds the topic furthest on: ``recorder_progress`` is the newest per-step stamp written, of
any topic. DDS delivers each topic on its own, so another can reach the recorder later (the
command 646 steps behind the others, seen once under load); it loses nothing while it stays
less than ``QOS_DEPTH - sync.recorder_window`` steps (1,500 in ``flexlink run``) behind that
one, and would lose its oldest messages beyond (docs/bags.md).

Draining
--------
The recorded subscriptions are not dispatched by the executor, one callback per message (ten
per plant step): a timer takes every message waiting on them every ``drain_period`` seconds
of wall time, writes them in the order they arrived (their DDS receive time, each topic in
its own order) with that receive time as log time (the node's clock at the drain when
``use_sim_time`` is set), then publishes ``recorder_progress`` with the newest per-step
stamp written. A message received after a drain started waits for the next drain (the topics
are taken one after the other, so an earlier message of a topic already taken could come
only then), so the log times in the bag never go back. The plant's flow control therefore
counts only what is in the bag. The bag is closed after a last drain, which writes what is
held too, so nothing that arrived is lost.

Priority
--------
Run as a process of its own (``main``), the recorder lowers the scheduling priority of all
its threads by ``nice`` (default 10) once it is ready (every per-step publisher matched: the
discovery with the graph's nodes runs at the priority it was started with). It is off the
loop's critical path: the plant's flow control waits for it when it falls
``sync.recorder_window`` steps behind, so nothing is lost when it gets less CPU. At a lower
priority the kernel no longer preempts the plant and the controller to wake the recorder's
DDS thread for each of the ten messages of a step: it takes them in batches (measured: its
wake-ups per step 7 to 10 -> 1 to 4, bench/README.md). ``nice:=0`` keeps the priority it was
started with. In one process (``flexlink run``'s default) the recorder shares the loop's
thread and ``nice`` does nothing.

Run: ``bag_recorder --ros-args -p output:=run1 [-p storage:=sqlite3] [-p scenario_file:=s.yaml]
[-p split.period:=1.0] [-p idle_timeout:=5.0] [-p drain_period:=0.005] [-p nice:=10]``.
SIGINT / SIGTERM close the bag cleanly (exit 0).
"""

import bisect
import math
import os
from pathlib import Path
import time
from typing import Any, Callable, Iterator, Sequence

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, SetParametersResult
from std_msgs.msg import Header

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag
from flexlink_msgs_py.ros.qos import qos_profile
from flexlink_msgs_py.ros.executors import run_node, take_waiting, wall_timer
from flexlink_msgs_py.params import LIFECYCLE_SPECS
from flexlink_msgs_py.ros.ros_params import check_startup_arguments

__all__ = ['RecorderNode', 'main', 'DRAIN_PERIOD_S', 'DRAIN_PERIOD_MAX_S', 'NICE',
           'lower_priority']

#: Default wall time between two drains of the recorded subscriptions [s].
DRAIN_PERIOD_S = 0.005
#: Longest drain period [s]: the DDS history (``contract.QOS_DEPTH`` messages per topic) then
#: holds what arrives between two drains up to 20,000 steps per second.
DRAIN_PERIOD_MAX_S = 0.1


#: Default increment of the recorder process's nice value (its own process only).
NICE = 10


def lower_priority(increment: int) -> int:
    """Lower the scheduling priority of every thread of this process by ``increment``.

    The DDS threads exist already when a node reads its parameters, and a nice value set on
    one thread does not reach the others (Linux schedules threads), so each one in
    ``/proc/self/task`` is set. Returns the new nice value of the calling thread.
    """
    own = os.getpriority(os.PRIO_PROCESS, 0)
    for task in Path('/proc/self/task').iterdir():
        tid = int(task.name)
        try:
            os.setpriority(os.PRIO_PROCESS, tid, min(
                os.getpriority(os.PRIO_PROCESS, tid) + increment, 19))
        except (OSError, ProcessLookupError):
            pass  # a thread that ended meanwhile
    return min(own + increment, 19)


#: Timer ticks (0.2 s each) between seeing every per-step publisher and announcing ready.
READY_TICKS = 3


class RecorderNode(Node):
    """Node ``bag_recorder``; see the module docstring.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node`.
    """

    #: The recorded subscriptions, which :meth:`drain` takes (not the executor).
    _drained: frozenset[Subscription] = frozenset()

    def __init__(self, own_process: bool = False, **kwargs: Any) -> None:
        super().__init__('bag_recorder', **kwargs)
        self.writer: bag.BagWriter | None = None
        self.write_error: str | None = None  # why the bag could not be written, when it could not
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.declare_parameter('output', '', ParameterDescriptor(
            description='bag directory to create (required; must not exist or be empty)',
            read_only=True))
        self.declare_parameter('storage', 'mcap', ParameterDescriptor(
            description="storage plugin: 'mcap' or 'sqlite3'", read_only=True))
        self.declare_parameter('scenario_file', '', ParameterDescriptor(
            description='scenario YAML file; its name and contents go into the bag '
                        'custom_data (optional)', read_only=True))
        self.declare_parameter('split.period', 1.0, ParameterDescriptor(
            description='simulated time per bag chunk [s] (> 0); a crash loses at most the '
                        'open chunk', read_only=True))
        self.declare_parameter('idle_timeout', 0.0, ParameterDescriptor(
            description='stop and close the bag after this many wall seconds without a '
                        'message, counted from the first message [s] (0 = never)'))
        self.declare_parameter('drain_period', DRAIN_PERIOD_S, ParameterDescriptor(
            description='wall time between two drains of the recorded subscriptions [s] '
                        f'(> 0, <= {DRAIN_PERIOD_MAX_S:g}); each drain writes what arrived and '
                        'reports it on recorder_progress', read_only=True))
        self.declare_parameter('nice', NICE, ParameterDescriptor(
            description='lower the scheduling priority of the recorder process by this much '
                        '(a nice increment, 0 to 19) when it runs as a process of its own: it '
                        "is off the loop's critical path (flow control) and takes its "
                        'messages in batches', read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=19, step=1)]))
        for spec in LIFECYCLE_SPECS:
            self.declare_parameter(spec.name, spec.default, ParameterDescriptor(
                description=spec.description))
        check_startup_arguments(self)
        self._end_ns: int | None = None  # stamp of the scenario's end event
        output = self.get_parameter('output').value
        if not output:
            raise ValueError('parameter output (bag directory) is required')
        custom = {}
        scenario = self.get_parameter('scenario_file').value
        if scenario:
            custom['scenario_file'] = str(Path(scenario))
            custom['scenario_yaml'] = Path(scenario).read_text(encoding='utf8')
        period_ns = contract.seconds_to_ns(self.get_parameter('split.period').value)
        qos = qos_profile()
        # Subscribe first: the bag stores the names the subscriptions resolved to (fully
        # qualified, namespace and remapping applied), as rosbag2 does. These subscriptions
        # are drained by a timer, not dispatched by the executor (see ``subscriptions``).
        self._subs = [self.create_subscription(topic.python_class, topic.name,
                                               self._callback(topic.name), qos, raw=True)
                      for topic in contract.RECORDED_TOPICS]
        self._drained = frozenset(self._subs)
        self._recorded = [(topic.name, sub) for topic, sub in
                          zip(contract.RECORDED_TOPICS, self._subs)]
        names = {topic.name: sub.topic_name
                 for topic, sub in zip(contract.RECORDED_TOPICS, self._subs)}
        self.writer = bag.open_writer(output, self.get_parameter('storage').value, custom,
                                      split_period_ns=period_ns, topic_names=names)
        #: Messages taken by a drain but received after it started (see :meth:`drain`).
        self._held: list[tuple[int, int, str, bytes]] = []
        self._unflushed = False
        self._progress_dirty = False
        self._announced = False
        self._all_seen_ticks = 0
        self._last_message: float | None = None
        # Log times: the node's clock (ROS time) when use_sim_time is set, else the system
        # clock read directly (what ROS time is then, without a Time object per message).
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self.progress_pub = self.create_publisher(
            contract.RECORDER_PROGRESS.python_class, contract.RECORDER_PROGRESS.name, qos)
        self._timer = wall_timer(self, 0.2, self._on_timer)
        self._drain_timer = wall_timer(self, self.get_parameter('drain_period').value,
                                       lambda: self.drain())
        self.create_subscription(contract.SCENARIO_EVENTS.python_class,
                                 contract.SCENARIO_EVENTS.name, self._on_scenario_event, qos)
        # Lowered once the recorder is ready: discovery with the graph's nodes runs at the
        # priority it was started with, so every publisher has matched before the first step.
        self._nice = self.get_parameter('nice').value if own_process else 0
        self.get_logger().info(f'recording {len(self._subs)} topics into {output} '
                               f'({self.writer.storage})')

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        result = SetParametersResult(successful=True)
        for param in params:
            value = param.value
            if param.name == 'storage' and value not in bag.STORAGES:
                result.successful = False
                result.reason = (f'storage {value!r} refused: must be one of '
                                 f'{sorted(bag.STORAGES)}')
            elif param.name == 'split.period' and not (isinstance(value, float) and value > 0):
                result.successful = False
                result.reason = f'split.period {value!r} refused: must be a float > 0 [s]'
            elif param.name == 'nice' and not (
                    isinstance(value, int) and not isinstance(value, bool)
                    and 0 <= value <= 19):
                result.successful = False
                result.reason = f'nice {value!r} refused: must be an integer in [0, 19]'
            elif param.name == 'drain_period' and not (
                    isinstance(value, float) and 0 < value <= DRAIN_PERIOD_MAX_S):
                result.successful = False
                result.reason = (f'drain_period {value!r} refused: must be a float in '
                                 f'(0, {DRAIN_PERIOD_MAX_S:g}] [s]')
            elif param.name == 'idle_timeout' and not (isinstance(value, float)
                                                       and 0 <= value < math.inf):
                result.successful = False
                result.reason = (f'idle_timeout {value!r} refused: must be a finite float '
                                 '>= 0 [s] (0 = never)')
            elif param.name == 'scenario_file' and value and not Path(value).is_file():
                result.successful = False
                result.reason = f'scenario_file {value!r} refused: must be a readable file'
            elif param.name == 'output' and value and Path(value).exists() and (
                    not Path(value).is_dir() or any(Path(value).iterdir())):
                result.successful = False
                result.reason = (f'output {value!r} refused: exists and is not an empty '
                                 'directory; a bag is never overwritten')
        return result

    @property
    def subscriptions(self) -> Iterator[Subscription]:
        """The subscriptions an executor dispatches: not the recorded ones (:meth:`drain`)."""
        drained = self._drained
        return (sub for sub in super().subscriptions if sub not in drained)

    def _callback(self, topic_name: str) -> Callable[[bytes], None]:
        """For an executor that dispatches the recorded subscriptions after all: one message."""
        def on_message(data: bytes) -> None:
            self._write([(time.time_ns(), 0, topic_name, data)])
        return on_message

    def drain(self, report: bool = True, final: bool = False) -> None:
        """Write every message waiting on the recorded subscriptions, in arrival order.

        Each topic's messages come in their order; across topics they are ordered by their
        DDS receive time (``received_timestamp``), which is also their log time (the node's
        clock now, with ``use_sim_time``). The topics are taken one after the other, so a
        message received while the drain runs may be taken on one topic and missed on one
        taken before it: what was received after the drain started is held for the next
        drain (sorted with what that one takes), so the log times written never go back.
        ``final`` (the last drain, :meth:`close_bag`) writes what is held too.
        ``recorder_progress`` reports the result unless ``report`` is false.

        Parameters
        ----------
        report : bool
            Publish ``recorder_progress`` after writing.
        final : bool
            Write every message taken or held, whatever its receive time.
        """
        writer = self.writer
        if writer is None or writer.closed:
            return
        started_ns = time.time_ns()  # the clock of received_timestamp (the system clock)
        batch = [(received, index, name, data)
                 for index, (received, _, name, data) in enumerate(self._held)]
        if not final or self.context.ok():
            for name, subscription in self._recorded:
                for data, info in take_waiting(subscription):
                    batch.append((info.get('received_timestamp') or time.time_ns(),
                                  len(batch), name, data))
        batch.sort()  # by receive time; the index keeps each topic's order on ties
        if final:
            self._held = []
        else:
            cut = bisect.bisect_right(batch, (started_ns, len(batch)))
            batch, self._held = batch[:cut], batch[cut:]
        if batch:
            self._write(batch, report)

    def _write(self, batch: Sequence[tuple[int, int, str, bytes]], report: bool = True) -> None:
        """Write ``(log time [ns], index, topic, bytes)`` records, then report progress."""
        writer = self.writer
        if writer is None or writer.closed:
            return
        now = self.get_clock().now().nanoseconds if self._sim_time else None
        try:
            for received, _, topic_name, data in batch:
                writer.write(topic_name, received if now is None else now, data)
        except OSError as error:
            self._write_failed(error)
            return
        self._last_message = time.monotonic()
        self._unflushed = True
        if report:
            self.publish_progress()

    def _on_scenario_event(self, msg: Any) -> None:
        t_ns, events = contract.read_events(msg)
        if self._end_ns is None and any(event.get('what') == contract.ScenarioEvent.END
                                        for event in events):
            self._end_ns = t_ns

    def run_over(self) -> bool:
        """True once the scenario ended the run (``run.exit_on_end``) and the bag holds its
        last step, with no message for half a second."""
        if self._end_ns is None or not self.get_parameter('run.exit_on_end').value:
            return False
        if self.writer is None or self._last_message is None:
            return True
        quiet = time.monotonic() - self._last_message
        return (self.writer.newest_stamp_ns or -1) >= self._end_ns and quiet > 0.5 or \
            quiet > 10.0

    def publish_progress(self) -> None:
        """Publish ``recorder_progress``: newest per-step stamp and messages written."""
        msg = Header()
        # called while the bag is open
        contract.ns_to_stamp(self.writer.newest_stamp_ns or 0,  # type: ignore[union-attr]
                             msg.stamp)
        msg.frame_id = str(self.writer.message_count)  # type: ignore[union-attr]
        self.progress_pub.publish(msg)
        self._progress_dirty = False

    def _on_timer(self) -> None:
        if self.writer is None or self.writer.closed:
            return
        if self._unflushed:
            # sqlite3: commit; mcap: buffered records to the file (a SIGKILL keeps them)
            try:
                self.writer.flush()
            except OSError as error:
                self._write_failed(error)
                return
            self._unflushed = False
        if not self._announced:
            # Ready once a publisher of every per-step topic is known and has had time to
            # match our subscription. A plant doing flow control (sync.recorder_window > 0)
            # waits for this before its first step, so no step is lost.
            # get_publisher_count() counts publishers matched to our own subscription (the
            # DDS endpoint match), not just publishers known to the ROS graph.
            if all(subscription.get_publisher_count() > 0 for topic, subscription
                   in zip(contract.RECORDED_TOPICS, self._subs) if topic.per_step):
                self._all_seen_ticks += 1
            if self._all_seen_ticks >= READY_TICKS:
                self._announced = True
                self.publish_progress()
                if self._nice:
                    self.get_logger().info(f'ready; priority lowered to nice '
                                           f'{lower_priority(self._nice)}')
        if self._progress_dirty or self._announced:
            # Also when nothing changed: a plant that subscribes late (or lost the ready
            # message) learns where the recorder is within one tick.
            self.publish_progress()
        timeout = self.get_parameter('idle_timeout').value
        if timeout > 0 and self._last_message is not None:
            idle = time.monotonic() - self._last_message
            if idle >= timeout:
                self.get_logger().info(f'no message for {idle:.1f} s, stopping')
                self.close_bag()
                self.context.try_shutdown()

    def _write_failed(self, error: OSError) -> None:
        """A write failed (a full disk, a removed folder): stop recording, say so once.

        The files closed so far stay as they are; the open one is left for
        ``flexlink bag repair``. The node exits with code 1 (its main loop ends on
        :attr:`write_error`); the context is left to its owner: in ``flexlink run``'s one
        process the other nodes share it, and shutting it down under them would fail their
        publishers.
        """
        self.write_error = f'{error.strerror or error}'
        self.get_logger().error(
            # the bag was open until now
            f'cannot write the bag {self.writer.path} '  # type: ignore[union-attr]
            f'({self.write_error}): recording stopped '
            f'after {self.writer.message_count} messages; '  # type: ignore[union-attr]
            f'the closed files are kept, '
            f'flexlink bag repair {self.writer.path} '  # type: ignore[union-attr]
            'makes the rest readable')
        self.writer = None

    def close_bag(self) -> None:
        """Close the bag (idempotent) after a last drain: complete last chunk and final
        ``metadata.yaml``."""
        self.drain(report=False, final=True)  # what arrived since the last drain, and is held
        if self.writer is not None and not self.writer.closed:
            try:
                self.writer.close()
            except OSError as error:
                self._write_failed(error)
                return
            self.get_logger().info(f'closed bag {self.writer.path}: '
                                   f'{self.writer.message_count} messages, '
                                   f'{self.writer.chunk_count} files')


def main(args: list[str] | None = None) -> int:
    """Console script ``bag_recorder`` (:func:`~flexlink_msgs_py.ros.executors.run_node`).

    SIGINT and SIGTERM only set a flag (rclpy's own handlers are not installed: they shut the
    context down at once, and a callback then in the middle of a bag write or a progress
    publication fails with a KeyboardInterrupt or an invalid-context error). The spin loop
    stops at the next safe point, between two callbacks, and the bag is closed outside any
    callback, so a signal at any instant leaves a complete bag and exit code 0. A refused
    configuration exits 2, a failed write 1.
    """
    run_node(lambda: RecorderNode(own_process=True), 'bag_recorder', args,
             outcome=lambda node: 1 if node.write_error else 0 if node.run_over() else None,
             cleanup=RecorderNode.close_bag,
             final=lambda node, code: 1 if node.write_error else code,
             startup_errors=(Exception,))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

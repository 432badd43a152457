"""The executor every flexlink node spins in.

rclpy's ``EventsExecutor`` (``rclpy.experimental``) dispatches callbacks from rmw events
instead of rebuilding a wait set on every spin; measured on the lockstep graph it is about
four times faster than ``SingleThreadedExecutor`` (bench/README.md). It is the default;
``FLEXLINK_EXECUTOR=single`` selects the ``SingleThreadedExecutor`` instead (for comparison
or should the experimental executor misbehave on some installation).
"""

from enum import Enum
import os
from types import FrameType
from typing import Any, Callable, TYPE_CHECKING, TypeVar

from rclpy.executors import Executor, SingleThreadedExecutor

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.subscription import Subscription
    from rclpy.timer import Timer

__all__ = ['make_executor', 'run_node', 'wall_timer', 'take_waiting', 'ExecutorKind',
           'EXECUTOR_ENV', 'CHECK_PERIOD_S']

#: Environment variable selecting the executor: ``events`` (default) or ``single``.
EXECUTOR_ENV = 'FLEXLINK_EXECUTOR'


class ExecutorKind(str, Enum):
    """Values of :data:`EXECUTOR_ENV`."""

    EVENTS = 'events'
    SINGLE = 'single'


def make_executor(context: 'Context | None' = None) -> Executor:
    """A new executor for ``context`` (default: the global context)."""
    choice = os.environ.get(EXECUTOR_ENV, ExecutorKind.EVENTS.value)
    try:
        kind = ExecutorKind(choice)
    except ValueError:
        raise ValueError(f'{EXECUTOR_ENV}={choice!r} refused: must be events or single') from None
    if kind is ExecutorKind.EVENTS:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def wall_timer(node: 'Node', period_s: float, callback: Callable[[], Any]) -> 'Timer':
    """A timer of ``period_s`` seconds of wall time on ``node``, whatever ``use_sim_time`` is.

    Watchdogs, re-sends and start-up polls measure wall time. On the node's own clock they
    would stop with ``use_sim_time`` true, since the simulated clock only advances when the
    loop they serve runs; on the steady clock they never do.
    """
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def take_waiting(subscription: 'Subscription') -> list[tuple[Any, dict[str, Any]]]:
    """Every message waiting on ``subscription``, oldest first, taken now.

    The messages are taken as an executor takes them (``rclpy.wait_for_message`` does the same):
    bytes for a raw subscription, else message objects. A node that needs several inputs for
    one step takes them all in one callback this way, so one wake-up of its executor serves
    the step; the executor's own events for the messages taken find nothing and call nothing.

    Returns
    -------
    list of (message, dict)
        Each message with its ``MessageInfo`` dict (``source_timestamp``,
        ``received_timestamp`` [ns], ...).
    """
    taken: list[tuple[Any, dict[str, Any]]] = []
    handle = subscription.handle
    msg_type, raw = subscription.msg_type, subscription.raw
    with handle:
        while True:
            message = handle.take_message(msg_type, raw)
            if message is None:
                return taken
            taken.append(message)


#: Wall time between two checks of the stop flag and of a node's outcome [s].
CHECK_PERIOD_S = 0.1


def _spin_until(executor: Executor, node: 'Node', done: Callable[[], bool]) -> None:
    """Dispatch callbacks until ``done()`` is true or the context shuts down.

    The dispatch loop stays inside the executor (``spin_until_future_complete``, the
    EventsExecutor's C++ loop): Python runs only the callbacks, never a ``spin_once`` per
    message. A steady timer checks ``done`` every :data:`CHECK_PERIOD_S` and completes the
    future the executor waits on.
    """
    import rclpy
    from rclpy.task import Future
    future = Future()

    def check() -> None:
        if not future.done() and done():
            future.set_result(True)
    timer = wall_timer(node, CHECK_PERIOD_S, check)
    try:
        while not future.done() and rclpy.ok(context=node.context):
            executor.spin_until_future_complete(future, timeout_sec=1.0)
    finally:
        timer.cancel()
        node.destroy_timer(timer)


_N = TypeVar('_N', bound='Node')


def run_node(factory: Callable[[], _N], node_name: str, args: list[str] | None = None,
             outcome: Callable[[_N], int | None] | None = None,
             on_end: Callable[[_N], object] | None = None, interrupted_code: int = 0,
             cleanup: Callable[[_N], object] | None = None,
             final: Callable[[_N, int], int] | None = None,
             startup_errors: tuple[type[BaseException], ...] | None = None) -> None:
    """The Jazzy ``main()`` of every flexlink node.

    ``rclpy.init``, construct with ``factory()``, spin, and at the end ``destroy_node`` and
    ``rclpy.try_shutdown``, with ``KeyboardInterrupt`` and ``ExternalShutdownException``
    caught. SIGINT and SIGTERM set a flag instead of rclpy's handlers shutting the context
    down under a running callback (a publish then fails with "publisher's context is
    invalid"): the loop stops between two callbacks, so a signal at any moment ends cleanly.
    Initial parameters that the node refuses end the process with exit code 2 and one line
    naming the node, the parameter (and the parameter file).

    Parameters
    ----------
    factory : callable
        ``factory()`` -> the node.
    node_name : str
        For messages.
    args : list of str, optional
        Command line (default ``sys.argv``).
    outcome : callable, optional
        ``outcome(node)`` -> None while the node runs, else its exit code: the loop ends.
    on_end : callable, optional
        ``on_end(node)`` before the node is destroyed, when ``outcome`` gave a code.
    interrupted_code : int
        Exit code after SIGINT / SIGTERM.
    cleanup : callable, optional
        ``cleanup(node)`` however the loop ended, outside any callback, before the node is
        destroyed (the recorder closes its bag there).
    final : callable, optional
        ``final(node, code)`` -> the exit code, after ``cleanup``.
    startup_errors : tuple of exception types, optional
        What ``factory()`` may raise on a refused configuration (default
        :data:`~flexlink_msgs_py.ros.ros_params.STARTUP_ERRORS`).
    """
    import gc
    import signal
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from flexlink_msgs_py.blas import one_blas_thread
    from flexlink_msgs_py.ros.ros_params import STARTUP_ERRORS, startup_refusal
    one_blas_thread()
    refused = STARTUP_ERRORS if startup_errors is None else startup_errors
    stop: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.append(signum)

    handled = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, on_signal) for sig in handled}
    node: _N | None = None
    code = interrupted_code
    try:
        try:
            # A broken parameter file fails in rclpy.init already.
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            for sig in handled:  # rclpy.init puts back the handlers it found at import
                signal.signal(sig, on_signal)
            node = factory()
            # The objects of the start-up (modules, the model, the design) are kept out of
            # the garbage collector's passes: fewer and shorter pauses while the node runs.
            gc.freeze()
        except refused as error:
            print(startup_refusal(node_name, error, args), file=sys.stderr, flush=True)
            code = 2
        else:
            result: list[int] = []

            def done() -> bool:
                if stop:
                    return True
                value = None if outcome is None else outcome(node)
                if value is not None:
                    result.append(value)
                return value is not None
            executor = make_executor(node.context)
            executor.add_node(node)
            _spin_until(executor, node, done)
            if result:
                code = result[0]
                if on_end is not None:
                    on_end(node)
            else:
                code = interrupted_code if stop else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = interrupted_code
    finally:
        if node is not None:
            if cleanup is not None:
                cleanup(node)
            if final is not None:
                code = final(node, code)
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if code:
        raise SystemExit(code)

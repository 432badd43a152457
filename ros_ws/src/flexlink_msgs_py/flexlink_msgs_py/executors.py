"""The executor every flexlink node spins in.

rclpy's ``EventsExecutor`` (``rclpy.experimental``) dispatches callbacks from rmw events
instead of rebuilding a wait set on every spin; measured on the lockstep graph it is about
four times faster than ``SingleThreadedExecutor`` (bench/README.md). It is the default;
``FLEXLINK_EXECUTOR=single`` selects the ``SingleThreadedExecutor`` instead (for comparison
or should the experimental executor misbehave on some installation).
"""

import os

from rclpy.executors import SingleThreadedExecutor

__all__ = ['make_executor', 'spin', 'run_node', 'wall_timer', 'EXECUTOR_ENV']

#: Environment variable selecting the executor: ``events`` (default) or ``single``.
EXECUTOR_ENV = 'FLEXLINK_EXECUTOR'


def make_executor(context=None):
    """A new executor for ``context`` (default: the global context)."""
    choice = os.environ.get(EXECUTOR_ENV, 'events')
    if choice not in ('events', 'single'):
        raise ValueError(f'{EXECUTOR_ENV}={choice!r} refused: must be events or single')
    if choice == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def wall_timer(node, period_s, callback):
    """A timer of ``period_s`` seconds of wall time on ``node``, whatever ``use_sim_time`` is.

    Watchdogs, re-sends and start-up polls measure wall time. On the node's own clock they
    would stop with ``use_sim_time`` true, since the simulated clock only advances when the
    loop they serve runs; on the steady clock they never do.
    """
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def spin(node, executor=None):
    """Spin ``node`` until its context shuts down (SIGINT, SIGTERM or ``try_shutdown``).

    ``EventsExecutor.spin()`` does not dispatch timers in this rclpy build, so the loop is
    written with ``spin_once``, which does.
    """
    import rclpy
    executor = make_executor(node.context) if executor is None else executor
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context):
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)


def run_node(factory, node_name, args=None):
    """The Jazzy ``main()`` of a flexlink node.

    ``rclpy.init``, construct with ``factory()``, spin until SIGINT / SIGTERM
    (``KeyboardInterrupt`` or ``ExternalShutdownException``), then ``destroy_node`` and
    ``rclpy.try_shutdown``. Initial parameters that the node refuses end the process with
    exit code 2 and one line naming the node, the parameter (and the parameter file).
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException

    from .ros_params import STARTUP_ERRORS, startup_refusal
    try:
        rclpy.init(args=args)
        node = factory()
    except STARTUP_ERRORS as error:
        print(startup_refusal(node_name, error, args), file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        rclpy.try_shutdown()
        return
    try:
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()

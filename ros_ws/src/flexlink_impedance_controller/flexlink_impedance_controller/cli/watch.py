"""``flexlink watch``: look at a running graph live, in a matplotlib window or in Foxglove.

``flexlink watch`` subscribes to the graph of a ROS domain and namespace (a ``flexlink run``
prints its domain; the graph of ``ros2 launch`` is in ``ROS_DOMAIN_ID``) and draws the tip
position with x_d and the wall, the contact force and the hub command with matplotlib, a few
times a second; without a display it writes the figure to ``--output`` instead.
``flexlink watch --foxglove`` serves the graph's topics over the Foxglove WebSocket protocol
(``foxglove_server``) for Foxglove or Lichtblick, with the layout shipped in share/.

Either way the watcher is a process of its own that only subscribes: the graph never waits
for it, and its run, bag and numbers are the same with and without it. Ctrl-C ends it
(exit 0); ``--exit-on-end`` ends the matplotlib view when the scenario ends the run, or when
every publisher of the watched topics has left without that end event reaching the watch (a
run that stopped on a fault, or ended while the watch was starved of CPU: DDS does not deliver
what a writer that has gone left unacknowledged).
"""

import argparse
import os
import sys
import time

from flexlink_msgs_py.cli.bag import add_server_arguments, server_host
from flexlink_msgs_py.errors import InputError

from flexlink_impedance_controller.analysis.views import WINDOW_S

# The live view, the watcher's node and the Foxglove server are imported by the functions that
# run them, not here: building the flexlink parser (register) imports this module, and needs
# none of them.

__all__ = ['register', 'watch_command', 'DEFAULT_RATE_HZ']

#: Redraws per second of the matplotlib view.
DEFAULT_RATE_HZ = 4.0
PROG = 'flexlink watch'


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``watch`` to an argparse subparsers object."""
    watch = subparsers.add_parser(
        'watch', help='watch a running graph live (matplotlib, or Foxglove with --foxglove)',
        description=__doc__.split('\n\n')[1].replace('\n', ' '))
    watch.add_argument('--foxglove', action='store_true',
                       help='serve the graph over the Foxglove WebSocket protocol instead of '
                       'drawing it')
    add_server_arguments(watch)
    watch.add_argument('--namespace', default='/', metavar='NS',
                       help='namespace of the graph (default /)')
    watch.add_argument('--domain-id', type=int, default=None, metavar='N',
                       help='ROS domain of the graph (default ROS_DOMAIN_ID, or 0)')
    watch.add_argument('--window', type=float, default=WINDOW_S, metavar='S',
                       help=f'simulated time shown [s] (default {WINDOW_S:g})')
    watch.add_argument('--rate', type=float, default=DEFAULT_RATE_HZ, metavar='HZ',
                       help=f'redraws per second (default {DEFAULT_RATE_HZ:g})')
    watch.add_argument('--output', default=None, metavar='PNG',
                       help='also write the figure to this PNG at every redraw (without a '
                       'display: only there)')
    watch.add_argument('--exit-on-end', action='store_true',
                       help='stop when the scenario ends the run, or when the graph leaves '
                       'without that end event reaching the watch (after a last redraw)')
    watch.set_defaults(func=watch_command)


def _fail(message, code=2):
    print(f'{PROG}: {message}', file=sys.stderr)
    return code


def _domain(requested):
    if requested is not None:
        value = requested
    else:
        text = os.environ.get('ROS_DOMAIN_ID', '').strip() or '0'
        try:
            value = int(text)
        except ValueError:
            raise InputError(f'ROS_DOMAIN_ID {text!r} refused: must be an integer in '
                             '[0, 232]') from None
    if not 0 <= value <= 232:
        raise InputError(f'ROS domain id {value} refused: must be an integer in [0, 232]')
    return value


def watch_command(args: argparse.Namespace) -> int:
    """Watch a running graph: matplotlib live view, or a Foxglove server (``--foxglove``)."""
    try:
        domain = _domain(args.domain_id)
        if not args.namespace.startswith('/'):
            raise InputError(f'--namespace {args.namespace!r} refused: must be absolute (start '
                             'with /)')
        if not args.foxglove:
            if args.host is not None:
                raise InputError('--host refused without --foxglove (the matplotlib view '
                                 'serves nothing)')
            if not args.window > 0 or not 0 < args.rate <= 30:
                raise InputError(f'--window {args.window:g} and --rate {args.rate:g} refused: '
                                 'the window must be > 0 s, the rate in (0, 30] Hz')
    except InputError as error:
        return _fail(str(error))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from flexlink_impedance_controller.nodes.watch_node import watch_context
    with watch_context(domain) as context:
        if args.foxglove:
            return _serve(args, context, domain)
        return _draw(args, context, domain)


def _serve(args, context, domain):
    from flexlink_msgs_py.foxglove.stream import check_port
    from flexlink_impedance_controller.analysis.live_view import layout_path
    from flexlink_impedance_controller.nodes.watch_node import serve_foxglove

    def ready(url):
        print(f'{PROG}: serving the graph of ROS domain {domain}, namespace {args.namespace}, '
              f'on {url}', flush=True)
        print(f'  Foxglove: Open connection > Foxglove WebSocket > {url}; layout '
              f'(Layouts > Import from file): {layout_path()}', flush=True)
    try:
        check_port(args.port)
        host = server_host(args, PROG)
        serve_foxglove(context, args.namespace, host, args.port, ready)
    except InputError as error:
        return _fail(str(error))
    return 0


def _interactive_backend():
    import matplotlib
    backend = matplotlib.get_backend().lower()
    try:
        from matplotlib.backends import backend_registry, BackendFilter
        return backend in backend_registry.list_builtin(BackendFilter.INTERACTIVE)
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup
        return backend in [b.lower() for b in rcsetup.interactive_bk]


def _draw(args, context, domain):
    from flexlink_impedance_controller.analysis.live_view import LiveView
    from flexlink_impedance_controller.nodes.watch_node import watching
    interactive = _interactive_backend()
    if not interactive and not args.output:
        import matplotlib
        return _fail(f'no display (matplotlib backend {matplotlib.get_backend()}): give '
                     '--output PNG to write the figure instead')
    with watching(context, args.namespace) as node:
        view = LiveView(args.window)
        figure = None
        if interactive:
            import matplotlib.pyplot as plt
            figure = plt.figure(figsize=(8, 6.5), layout='constrained')
            view.create_figure(figure)
            plt.show(block=False)
        else:
            view.create_figure()
        print(f'{PROG}: watching the graph of ROS domain {domain}, namespace {args.namespace}'
              + (f'; drawing into {args.output}' if args.output else ''), flush=True)
        period = 1.0 / args.rate
        graph_seen = False  # a publisher of the watched topics was there
        left = 0  # redraws since the last publisher left, nothing arriving
        try:
            while True:
                if interactive:
                    plt.pause(period)
                    if not plt.fignum_exists(figure.number):
                        break  # the window was closed
                else:
                    time.sleep(period)
                frames = node.frames.take(timeout=0)
                view.ingest(frames)
                view.draw()
                if interactive:
                    figure.canvas.draw_idle()
                if args.output:
                    view.save(args.output)
                if args.exit_on_end and view.ended:
                    break
                if args.exit_on_end:
                    publishers = node.publisher_count()
                    graph_seen = graph_seen or publishers > 0
                    left = left + 1 if graph_seen and not publishers and not frames else 0
                    if left >= 2:  # a redraw after they left got what was in flight
                        print(f'{PROG}: the graph left without its end event reaching the '
                              'watch', flush=True)
                        break
        except KeyboardInterrupt:
            pass
    print(f'{PROG}: {view.decoded} messages drawn, {node.frames.dropped} dropped (queue full), '
          f'{view.refused} refused', flush=True)
    return 0

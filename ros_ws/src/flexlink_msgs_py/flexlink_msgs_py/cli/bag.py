"""``flexlink bag``: look into a recorded bag and make the remains of a crashed one readable.

``flexlink bag info BAG`` prints the storage, files, message count, duration and topics.
``flexlink bag repair BAG`` keeps every complete chunk, salvages the readable messages of a
damaged or still open one (a recorder killed with SIGKILL leaves its open chunk unfinished),
keeps the damaged file renamed ``*.damaged`` and rewrites ``metadata.yaml``; recorded data is
never deleted (see :func:`flexlink_msgs_py.bag.io.repair_bag`).

``flexlink bag serve BAG`` plays a bag to Foxglove over its WebSocket protocol, in simulated
time, with the player's ``rate``, ``loop`` and ``start_offset`` (see
:mod:`flexlink_msgs_py.foxglove.stream`).

Exit codes: 0 success, 1 a damaged bag (``info``: a file missing, incomplete or corrupted, its
``metadata.yaml`` included; each is named) or nothing recoverable (``repair``), 2 bad input (no
such directory, a folder that holds no bag).
"""

import argparse
from pathlib import Path
import sys
import time

__all__ = ['register', 'bag_command', 'serve_bag', 'add_server_arguments', 'server_host',
           'SETTLE_S']

#: Wall time [s] ``serve`` waits after the first subscription, for the client's others, and
#: after the last message, for the clients to receive it before the server stops.
SETTLE_S = 1.0


def register(subparsers: 'argparse._SubParsersAction[argparse.ArgumentParser]') -> None:
    """Add ``bag`` with its ``info`` and ``repair`` actions to an argparse subparsers object."""
    parser = subparsers.add_parser('bag', help='inspect or repair a recorded bag',
                                   description=__doc__.split('\n\n')[0])
    actions = parser.add_subparsers(dest='bag_action', metavar='ACTION')
    actions.required = True
    info = actions.add_parser('info', help='summary of a bag (storage, topics, counts)')
    info.add_argument('bag', metavar='BAG', help='bag directory')
    info.set_defaults(func=bag_command)
    repair = actions.add_parser('repair', help='make the remains of a crashed recording '
                                'readable (keeps everything, rewrites metadata.yaml)')
    repair.add_argument('bag', metavar='BAG', help='bag directory')
    repair.set_defaults(func=bag_command)
    serve = actions.add_parser('serve', help='play a bag to Foxglove (WebSocket protocol) in '
                               'simulated time', description=serve_bag.__doc__)
    serve.add_argument('bag', metavar='BAG', help='bag directory')
    serve.add_argument('--rate', type=float, default=1.0, metavar='R',
                       help='playback speed: 1 = simulated time as it passed in the run, 0 = as '
                       'fast as possible (default 1)')
    serve.add_argument('--loop', action='store_true', help='start again at the end')
    serve.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                       help='skip this much simulated time from the start [s]')
    serve.add_argument('--no-wait', dest='wait', action='store_false',
                       help='play at once (default: wait until a client subscribes)')
    add_server_arguments(serve)
    serve.set_defaults(func=bag_command)


def add_server_arguments(parser: argparse.ArgumentParser) -> None:
    """``--host`` and ``--port`` of a Foxglove WebSocket server (shared with ``watch``)."""
    from flexlink_msgs_py.foxglove.defaults import DEFAULT_HOST, DEFAULT_PORT
    parser.add_argument('--host', default=None, metavar='ADDRESS',
                        help=f'address to serve on (default {DEFAULT_HOST}, this machine only; '
                        'another one serves every machine that reaches it, without '
                        'authentication)')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT, metavar='N',
                        help=f'TCP port (default {DEFAULT_PORT}; 0 = any free port)')


def server_host(args: argparse.Namespace, prog: str) -> str:
    """The host to serve on from ``--host``; a warning on stderr for a non-loopback one."""
    from flexlink_msgs_py.foxglove.defaults import DEFAULT_HOST
    from flexlink_msgs_py.foxglove.stream import host_warning
    host = DEFAULT_HOST if args.host is None else args.host
    warning = host_warning(host)
    if warning:
        print(f'{prog}: warning: {warning}', file=sys.stderr, flush=True)
    return host


def _fail(message: str, code: int) -> int:
    print(f'flexlink bag: {message}', file=sys.stderr)
    return code


def _looks_like_bag(path: Path) -> bool:
    for entry in path.iterdir():
        if entry.name == 'metadata.yaml' or entry.suffix in ('.mcap', '.db3') \
                or (entry.is_dir() and entry.name.startswith('_open_chunk_')):
            return True
    return False


def bag_command(args: argparse.Namespace) -> int:
    """Run ``flexlink bag info|repair|serve BAG``; return the exit code."""
    if args.bag_action == 'serve':
        return serve_bag(args)
    from flexlink_msgs_py.bag import io as bag
    path = Path(args.bag)
    if not path.is_dir():
        return _fail(f'{path}: no such bag directory', 2)
    if args.bag_action == 'repair':
        if not _looks_like_bag(path):
            return _fail(f'{path}: not a bag (no metadata.yaml, no .mcap or .db3 chunk, no '
                         'open chunk); nothing changed', 2)
        try:
            report = bag.repair_bag(path)
        except (OSError, ValueError) as error:
            return _fail(f'{path}: cannot repair: {error}', 2)
        print(f'{path}: {len(report["complete"])} complete file(s) kept, '
              f'{len(report["salvaged"])} salvaged, {len(report["damaged"])} damaged file(s) '
              f'kept renamed; {report["message_count"]} messages readable')
        for name, count in report['salvaged'].items():
            print(f'  salvaged {name}: {count} messages')
        for name in report['damaged']:
            print(f'  kept     {name}')
        if not report['message_count']:
            return _fail(f'{path}: nothing recoverable (no readable message)', 1)
    if not (path / 'metadata.yaml').is_file():
        if _looks_like_bag(path):  # the files of a bag whose metadata.yaml is lost: damaged
            return _fail(f'{path}: damaged bag: metadata.yaml missing; flexlink bag repair '
                         f'{path} rebuilds it from the files', 1)
        return _fail(f'{path}: not a bag (no metadata.yaml, no .mcap or .db3 file)', 2)
    try:
        info = bag.bag_info(path)
    except (OSError, ValueError, KeyError, TypeError) as error:
        reason = ' '.join(str(error).split())
        return _fail(f'{path}: damaged bag: metadata.yaml unreadable ({reason}); flexlink bag '
                     f'repair {path} rebuilds it from the files', 1)
    problems = bag.check_bag(path) if args.bag_action == 'info' else []
    if not problems:  # the simulated span, from the stamps: the files are all read
        from rosbags.rosbag2.errors import ReaderError
        try:
            info['simulated_span_ns'] = bag.simulated_span(path)
        except (OSError, ValueError, ReaderError):
            pass
    print(bag.format_bag_info(info))
    if args.bag_action == 'info':
        if problems:
            for problem in problems:
                print(f'  damaged: {problem}')
            return _fail(f'{path}: damaged bag ({len(problems)} file(s)); flexlink bag repair '
                         f'{path} keeps what is readable', 1)
    return 0


def serve_bag(args: argparse.Namespace) -> int:
    """Play a bag to Foxglove over its WebSocket protocol, in simulated time.

    Every topic of the bag is a channel (CDR with the bag's ros2msg schemas), the clock topic
    is the server's time. Open ws://127.0.0.1:8765 in Foxglove (Open connection, Foxglove
    WebSocket) with the layout flexlink watch --foxglove names. Ends at the end of the bag
    (exit 0) unless --loop; Ctrl-C ends it at any time (exit 130).
    """
    from flexlink_msgs_py.bag import io as bag
    from flexlink_msgs_py.errors import InputError
    from flexlink_msgs_py.foxglove.stream import (
        bag_channels, check_port, FoxgloveStream, play_bag, stderr_sink)
    path = Path(args.bag)
    prog = 'flexlink bag serve'
    if not (path / 'metadata.yaml').is_file():
        return _fail(f'{path}: not a bag (no metadata.yaml)', 2)
    if not args.rate >= 0 or not args.start_offset >= 0:
        return _fail(f'--rate {args.rate} and --start-offset {args.start_offset} refused: must '
                     'be >= 0', 2)
    try:
        check_port(args.port)
        host = server_host(args, prog)
        info = bag.bag_info(path)
        problems = bag.check_bag(path)
        if problems:
            return _fail(f'{path}: damaged bag ({"; ".join(problems)}); flexlink bag repair '
                         f'{path} keeps what is readable', 1)
        stream = FoxgloveStream(bag_channels(info), host, args.port, name=f'flexlink {path.name}',
                                log=stderr_sink(prog))
    except InputError as error:
        return _fail(str(error), 2)
    except (OSError, ValueError, KeyError, TypeError) as error:
        return _fail(f'{path}: unreadable metadata.yaml ({error})', 2)
    try:
        print(f'{prog}: {path} on {stream.url} ({len(stream.topics)} topics, rate '
              f'{args.rate:g}{", loop" if args.loop else ""})', flush=True)
        if args.wait:
            print(f'{prog}: waiting for a client (Foxglove: Open connection, Foxglove '
                  f'WebSocket, {stream.url})', flush=True)
            while not stream.stats()['subscriptions']:
                time.sleep(0.05)
            time.sleep(SETTLE_S)
        served = play_bag(stream, path, args.rate, args.loop, args.start_offset)
        # the clients' last messages are still on their way: stopping now would drop them
        time.sleep(SETTLE_S)
        print(f'{prog}: served {served} messages', flush=True)
    finally:
        stream.close()
    return 0

"""``flexlink bag``: look into a recorded bag and make the remains of a crashed one readable.

``flexlink bag info BAG`` prints the storage, files, message count, duration and topics.
``flexlink bag repair BAG`` keeps every complete chunk, salvages the readable messages of a
damaged or still open one (a recorder killed with SIGKILL leaves its open chunk unfinished),
keeps the damaged file renamed ``*.damaged`` and rewrites ``metadata.yaml``; recorded data is
never deleted (see :func:`flexlink_msgs_py.bag.repair_bag`).

Exit codes: 0 success, 1 a damaged bag (``info``: a file missing, incomplete or corrupted, its
``metadata.yaml`` included; each is named) or nothing recoverable (``repair``), 2 bad input (no
such directory, a folder that holds no bag).
"""

import argparse
from pathlib import Path
import sys

__all__ = ['register', 'bag_command']


def register(subparsers: argparse._SubParsersAction) -> None:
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


def _fail(message, code):
    print(f'flexlink bag: {message}', file=sys.stderr)
    return code


def _looks_like_bag(path):
    for entry in path.iterdir():
        if entry.name == 'metadata.yaml' or entry.suffix in ('.mcap', '.db3') \
                or (entry.is_dir() and entry.name.startswith('_open_chunk_')):
            return True
    return False


def bag_command(args: argparse.Namespace) -> int:
    """Run ``flexlink bag info|repair BAG``; return the exit code."""
    from . import bag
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
    print(bag.format_bag_info(info))
    if args.bag_action == 'info':
        problems = bag.check_bag(path)
        if problems:
            for problem in problems:
                print(f'  damaged: {problem}')
            return _fail(f'{path}: damaged bag ({len(problems)} file(s)); flexlink bag repair '
                         f'{path} keeps what is readable', 1)
    return 0

"""Run a command, pass its output on line by line, and say that it is still working whenever
it has been silent for a while.

The Makefile's install steps run through it: pip collects the packages with a line each, then
unpacks all of them without a word (minutes on 2 cores, more than a minute idle), and a
terminal or CI log that shows nothing for that long looks hung::

    python3 tools/heartbeat.py [--every SECONDS] -- COMMAND [ARGUMENT ...]

Only the standard library (it runs before the virtualenv exists). The exit status is the
command's (130 after Ctrl-C, which reaches the command too, being sent to the whole
foreground process group).
"""

from __future__ import annotations

import argparse
import os
import queue
import subprocess
import sys
import threading
import time
from typing import IO, Optional, Sequence


def _pump(stream: IO[bytes], lines: 'queue.Queue[Optional[bytes]]') -> None:
    """Put each line of the stream on the queue, then None at its end."""
    for line in iter(stream.readline, b''):
        lines.put(line)
    lines.put(None)


def run(command: Sequence[str], every_s: float, out: IO[bytes]) -> int:
    """Run the command, copy its output (stdout and stderr) to ``out`` as it comes, and write
    a line when it has been silent for ``every_s`` seconds.

    Parameters
    ----------
    command : sequence of str
        The program and its arguments.
    every_s : float
        Seconds of silence before each "still running" line [s].
    out : binary stream
        Where its output and the heartbeat lines go.

    Returns
    -------
    int
        The command's exit status.
    """
    env = dict(os.environ, PYTHONUNBUFFERED='1')  # a Python child writes its lines at once
    process = subprocess.Popen(list(command), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               stdin=subprocess.DEVNULL, env=env)
    assert process.stdout is not None
    lines: 'queue.Queue[Optional[bytes]]' = queue.Queue()
    threading.Thread(target=_pump, args=(process.stdout, lines), daemon=True).start()
    start = last = time.monotonic()
    while True:
        try:
            line = lines.get(timeout=min(every_s, 1.0))
        except queue.Empty:
            now = time.monotonic()
            if now - last >= every_s:
                out.write(f'  ... still running, {now - start:.0f} s into this step\n'.encode())
                out.flush()
                last = now
            continue
        if line is None:
            break
        out.write(line)
        out.flush()
        last = time.monotonic()
    return process.wait()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command line: ``heartbeat.py [--every S] -- COMMAND ...``; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--every', type=float, default=15.0, metavar='SECONDS',
                        help='seconds of silence before each "still running" line (15)')
    parser.add_argument('command', nargs=argparse.REMAINDER)
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ['--'] else args.command
    if not command:
        parser.error('no command given')
    if not args.every > 0:
        parser.error(f'--every {args.every} refused: must be a positive number of seconds')
    try:
        return run(command, args.every, sys.stdout.buffer)
    except KeyboardInterrupt:
        return 130
    except OSError as error:
        print(f'heartbeat: cannot run {command[0]}: {error}', file=sys.stderr)
        return 127


if __name__ == '__main__':
    sys.exit(main())

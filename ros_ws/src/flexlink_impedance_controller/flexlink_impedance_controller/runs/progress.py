"""Progress lines of long commands: done so far, rate and time left (no rclpy).

:class:`ProgressLine` prints one line of what a job has done: on a terminal rewritten in place
twice a second, off a terminal a new line every :data:`OFF_TERMINAL_PERIOD_S`. On a terminal
the line ends with a carriage return, the cursor back at its start: a log line another part
of the process writes (the ROS nodes' own lines, written by rcutils) then overwrites it and
ends with its newline, and the next progress line is drawn below it, never run into a log
line. :class:`Ticker` prints it from a thread of its own, so the line moves on while the
thread that does the work is busy (an executor that dispatches callbacks for seconds on
end).
"""

import math
import sys
import threading
import time
from typing import Callable, Optional, TextIO

__all__ = ['ProgressLine', 'Ticker', 'TERMINAL_PERIOD_S', 'OFF_TERMINAL_PERIOD_S',
           'time_left_text']

#: Period of the line on a terminal [s, wall].
TERMINAL_PERIOD_S = 0.5
#: Period of the line off a terminal (a log file, a pipe) [s, wall].
OFF_TERMINAL_PERIOD_S = 5.0


def time_left_text(done: float, total: float, elapsed_s: float) -> str:
    """``'12 s left'`` at the rate so far (``'? left'`` before any progress).

    Parameters
    ----------
    done, total : float
        Work done and in all (any unit, the same for both).
    elapsed_s : float
        Wall time spent on ``done`` [s].
    """
    if not (done > 0 and elapsed_s > 0 and math.isfinite(total)):
        return '? left'
    left = max(0.0, (total - done) * elapsed_s / done)
    if left >= 120.0:
        return f'{left / 60.0:.0f} min left'
    return f'{left:.0f} s left'


class ProgressLine:
    """One progress line, printed at most once per period.

    Parameters
    ----------
    text : callable
        ``text(elapsed_s) -> str``: the line (without the leading indentation).
    stream : text stream, optional
        Default ``sys.stderr``.
    interactive : bool, optional
        Rewrite the line in place; default: whether ``stream`` is a terminal.
    monotonic : callable, optional
        The wall clock [s] (for tests).
    """

    def __init__(self, text: Callable[[float], str], stream: Optional[TextIO] = None,
                 interactive: Optional[bool] = None,
                 monotonic: Callable[[], float] = time.monotonic):
        self.text = text
        self.stream = stream if stream is not None else sys.stderr
        if interactive is None:
            isatty = getattr(self.stream, 'isatty', None)
            interactive = bool(isatty and isatty())
        self.interactive = interactive
        self.monotonic = monotonic
        self.started = monotonic()
        self.period_s = TERMINAL_PERIOD_S if interactive else OFF_TERMINAL_PERIOD_S
        self._printed: Optional[float] = None
        self._lock = threading.Lock()

    @property
    def shown(self) -> bool:
        """True once a line has been printed."""
        return self._printed is not None

    def show(self, force: bool = False) -> bool:
        """Print the line if a period has passed since the last one (or ``force``); return
        whether it was printed."""
        with self._lock:
            now = self.monotonic()
            if not force and self._printed is not None and now - self._printed < self.period_s:
                return False
            self._printed = now
            line = '  ' + self.text(now - self.started)
            try:
                if self.interactive:
                    # Cleared to the end, cursor back at the start: a log line overwrites it.
                    self.stream.write(line + '\x1b[K\r')
                else:
                    self.stream.write(line + '\n')
                self.stream.flush()
            except (OSError, ValueError):
                pass  # the stream is closed: the job goes on without its progress
            return True


class Ticker:
    """Calls ``line.show()`` from a daemon thread every ``period_s`` until stopped.

    ``start()`` and ``stop()``, or a context manager (on exit the thread is stopped and
    joined).
    """

    def __init__(self, line: ProgressLine, period_s: Optional[float] = None):
        self.line = line
        self.period_s = period_s if period_s is not None else min(line.period_s, 0.5)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='flexlink-progress',
                                        daemon=True)

    def _run(self):
        while not self._stop.wait(self.period_s):
            self.line.show()

    def start(self) -> 'Ticker':
        """Start the thread; return self."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and wait for it (again: nothing more)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        return False

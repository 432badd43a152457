"""Progress lines: on a terminal in place (log lines overwrite them), off one every 5 s, from a
thread of their own, with the time left."""

import io
import threading

from flexlink_impedance_controller.runs.progress import (
    OFF_TERMINAL_PERIOD_S, ProgressLine, Ticker, time_left_text)


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_off_a_terminal_one_line_every_5_s():
    clock, stream = FakeClock(), io.StringIO()
    line = ProgressLine(lambda elapsed: f'at {elapsed:.1f}', stream, interactive=False,
                        monotonic=clock)
    assert OFF_TERMINAL_PERIOD_S == 5.0
    printed = []
    for now in (100.0, 102.0, 104.9, 105.1, 109.0, 110.2):
        clock.now = now
        printed.append(line.show())
    assert printed == [True, False, False, True, False, True]
    assert stream.getvalue() == '  at 0.0\n  at 5.1\n  at 10.2\n'
    assert line.show(force=True) and stream.getvalue().endswith('  at 10.2\n  at 10.2\n')


def test_on_a_terminal_the_line_is_rewritten_and_leaves_the_cursor_at_its_start():
    clock, stream = FakeClock(), io.StringIO()
    line = ProgressLine(lambda elapsed: f'at {elapsed:.1f}', stream, interactive=True,
                        monotonic=clock)
    line.show()
    clock.now += 0.6
    line.show()
    # No newline: a log line written next starts at column 0, over the progress line.
    assert stream.getvalue() == '  at 0.0\x1b[K\r  at 0.6\x1b[K\r'


def test_time_left_at_the_rate_so_far():
    assert time_left_text(1.0, 5.0, 2.0) == '8 s left'
    assert time_left_text(10.0, 100.0, 60.0) == '9 min left'
    assert time_left_text(0.0, 5.0, 3.0) == '? left'
    assert time_left_text(5.0, 5.0, 3.0) == '0 s left'


def test_ticker_prints_while_the_working_thread_is_busy():
    # The worker never calls show(): every line comes from the ticker's thread, each with a
    # larger value than the one before.
    stream = io.StringIO()
    done = {'steps': 0}
    line = ProgressLine(lambda elapsed: f'steps {done["steps"]}', stream, interactive=False)
    line.period_s = 0.01
    finished = threading.Event()
    with Ticker(line, period_s=0.01):
        while not finished.is_set():
            done['steps'] += 1  # busy work between the ticks
            lines = stream.getvalue().splitlines()
            if len(lines) >= 3 and len({*lines}) >= 3:
                finished.set()
            finished.wait(0.001)
    values = [int(text.split()[-1]) for text in stream.getvalue().splitlines()]
    assert len(values) >= 3
    assert values == sorted(values) and values[-1] > values[0]

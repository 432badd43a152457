"""Tests of experiments.workers without a process: argument checks, the worker loop, the
shutdown steps and the ordering of :func:`ordered_map` on stand-ins.

The worker processes themselves (fork, signals, a killed worker, Ctrl-C) are tested in
tests/system/test_workers.py. Here the stand-ins are threads with real pipes: a worker
thread runs the module's own worker loop (``_serve``), its ``os._exit`` ends the thread, and
``signal.signal`` writes into a table (threads other than the main one cannot set handlers).
"""

from multiprocessing import Pipe
from multiprocessing.connection import Connection
import os
import re
import signal
import threading

import pytest

from flexlink_impedance_controller.experiments import workers
from flexlink_impedance_controller.experiments.workers import ordered_map, stop_workers, WorkerLost


class Exited(BaseException):
    """``os._exit`` of a stand-in worker: ends its thread with the exit code."""

    def __init__(self, code):
        super().__init__(code)
        self.code = code


class Signals:
    """A handler table in place of ``signal.signal``; ``calls`` lists every change."""

    def __init__(self):
        self.table = {signal.SIGINT: 'python handler', signal.SIGTERM: signal.SIG_DFL}
        self.original = dict(self.table)
        self.calls = []
        self.lock = threading.Lock()

    def __call__(self, sig, handler):
        with self.lock:
            self.calls.append((sig, handler))
            previous, self.table[sig] = self.table.get(sig), handler
            return previous


@pytest.fixture
def signals(monkeypatch):
    table = Signals()
    monkeypatch.setattr(workers.signal, 'signal', table)

    def exit_(code):
        raise Exited(code)
    monkeypatch.setattr(workers.os, '_exit', exit_)
    return table


class FakeConnection:
    """The worker's end of a pipe: ``recv`` hands out ``tasks``, ``send`` records."""

    def __init__(self, tasks, refuse=()):
        self.tasks, self.sent, self.refuse = list(tasks), [], refuse

    def recv(self):
        if not self.tasks:
            raise EOFError
        return self.tasks.pop(0)

    def send(self, answer):
        if answer[2] in self.refuse:
            raise TypeError('cannot pickle')
        self.sent.append(answer)


def serve(connection, function, initializer=None, initargs=()):
    with pytest.raises(Exited) as exited:
        workers._serve(connection, function, initializer, initargs)
    return exited.value.code


# --- ordered_map's arguments --------------------------------------------------------------

@pytest.mark.parametrize('count', [0, -1, True, 1.5, '2', None])
def test_ordered_map_refuses_a_worker_count_that_is_no_positive_integer(count):
    with pytest.raises(ValueError, match='^' + re.escape(
            f'workers must be an integer >= 1, found {count!r}') + '$'):
        list(ordered_map(abs, [1, 2], count))


def test_ordered_map_of_no_items_starts_no_worker():
    # tests/unit/conftest.py refuses a process: none is started for nothing to do.
    assert list(ordered_map(abs, [], 4)) == []
    assert list(ordered_map(abs, iter(()), 1)) == []


# --- the worker loop ----------------------------------------------------------------------

def test_a_worker_answers_each_item_with_its_index_and_exits_0_when_told(signals):
    connection = FakeConnection([(0, 3), (1, -2), (2, 'x'), None, (3, 9)])
    assert serve(connection, lambda item: item * item) == 0
    (i0, ok0, v0), (i1, ok1, v1), (i2, ok2, v2) = connection.sent
    assert (i0, ok0, v0) == (0, True, 9) and (i1, ok1, v1) == (1, True, 4)
    # The error of an item is sent back for the main process to raise, in its place.
    assert (i2, ok2) == (2, False) and isinstance(v2, TypeError)
    assert connection.tasks == [(3, 9)]  # nothing read after the end
    # SIGTERM at its default action, SIGINT the main process's.
    assert signals.calls[:2] == [(signal.SIGTERM, signal.SIG_DFL),
                                 (signal.SIGINT, signal.SIG_IGN)]


def test_a_result_that_cannot_be_sent_is_sent_as_an_error(signals):
    unsendable = object()
    connection = FakeConnection([(0, 1), (1, 2), None], refuse=(unsendable,))
    assert serve(connection, lambda item: unsendable if item == 2 else item) == 0
    assert connection.sent[0] == (0, True, 1)
    index, ok, error = connection.sent[1]
    assert (index, ok) == (1, False) and isinstance(error, RuntimeError)
    assert str(error) == 'the result of item 1 cannot be sent back: cannot pickle'


def test_a_worker_whose_main_process_is_gone_or_whose_initializer_fails_exits_1(signals):
    connection = FakeConnection([(0, 1)])  # then EOF: the main process's end closed
    assert serve(connection, abs) == 1
    assert connection.sent == [(0, True, 1)]
    started = []
    connection = FakeConnection([(0, 1), None])
    assert serve(connection, abs, started.append, ('ready',)) == 0
    assert started == ['ready']

    def broken(*args):
        raise OSError('no such device')
    connection = FakeConnection([(0, 1), None])
    assert serve(connection, abs, broken) == 1
    assert connection.sent == [] and connection.tasks == [(0, 1), None]


# --- the shutdown steps -------------------------------------------------------------------

class FakeProcess:
    """A worker process stand-in for the shutdown steps; ``log`` is shared and ordered."""

    def __init__(self, name, log, alive=True, obeys_sigterm=True):
        self.name, self.log, self.obeys = name, log, obeys_sigterm
        self.exitcode = None if alive else 0

    def is_alive(self):
        return self.exitcode is None

    def terminate(self):
        self.log.append(('terminate', self.name))
        if self.obeys:
            self.exitcode = -signal.SIGTERM

    def kill(self):
        self.log.append(('kill', self.name))
        self.exitcode = -signal.SIGKILL

    def join(self, timeout=None):
        self.log.append(('join', self.name, timeout))


def test_stop_workers_kills_what_sigterm_did_not_end_with_signals_ignored_meanwhile(signals):
    log = []
    done = FakeProcess('done', log, alive=False)
    obeys = FakeProcess('obeys', log)
    stuck = FakeProcess('stuck', log, obeys_sigterm=False)
    stop_workers([done, obeys, stuck], grace_s=0.25)
    assert log == [('terminate', 'obeys'), ('terminate', 'stuck'),
                   ('join', 'obeys', 0.25), ('join', 'stuck', 0.25),
                   ('kill', 'stuck'), ('join', 'stuck', None)]
    assert signals.calls[:2] == [(signal.SIGINT, signal.SIG_IGN),
                                 (signal.SIGTERM, signal.SIG_IGN)]
    assert signals.table == signals.original  # the handlers are back


class EndConnection:
    def __init__(self, name, log, fails=None):
        self.name, self.log, self.fails = name, log, fails

    def send(self, message):
        if self.fails:
            raise self.fails
        self.log.append(('send', self.name, message))

    def close(self):
        self.log.append(('close', self.name))


def test_the_end_tells_every_worker_and_kills_none_that_exited(signals):
    log = []
    processes = [FakeProcess('a', log, alive=False), FakeProcess('b', log, alive=False)]
    connections = [EndConnection('a', log), EndConnection('b', log, fails=OSError('closed'))]
    workers._end(processes, connections, grace_s=1.5)
    assert log == [('send', 'a', None), ('join', 'a', 1.5), ('join', 'b', 1.5),
                   ('close', 'a'), ('close', 'b')]
    assert signals.table == signals.original


def test_the_end_at_once_sends_sigterm_and_kills_after_the_grace(signals):
    log = []
    processes = [FakeProcess('exited', log, alive=False),
                 FakeProcess('stuck', log, obeys_sigterm=False)]
    connections = [EndConnection('exited', log, fails=ValueError('closed')),
                   EndConnection('stuck', log)]
    workers._end(processes, connections, grace_s=0.0, at_once=True)
    assert log == [('send', 'stuck', None), ('terminate', 'stuck'), ('kill', 'stuck'),
                   ('join', 'exited', 0.0), ('join', 'stuck', 0.0),
                   ('close', 'exited'), ('close', 'stuck')]
    assert processes[1].exitcode == -signal.SIGKILL
    assert signals.table == signals.original


# --- ordered_map's order, on worker threads -----------------------------------------------

class ThreadWorker:
    """``context.Process`` for :func:`ordered_map`: the worker loop in a thread.

    The worker gets its own descriptor of its pipe end (as a forked child has), the
    sentinel is the read end of a pipe closed when the thread ends.
    """

    count = 0

    def __init__(self, target, daemon, args):
        connection, *rest = args
        self.connection = Connection(os.dup(connection.fileno()))
        self.target, self.rest = target, rest
        self.exitcode = None
        self.sentinel, self._done = os.pipe()
        ThreadWorker.count += 1
        self.pid = 1000 + ThreadWorker.count
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        try:
            self.target(self.connection, *self.rest)
        except Exited as exited:
            self.exitcode = exited.code
        finally:
            self.connection.close()
            os.close(self._done)

    def start(self):
        self.thread.start()

    def terminate(self):
        pass  # a thread cannot be ended: the tests' workers end when told

    kill = terminate

    def join(self, timeout=None):
        self.thread.join(timeout)


class ThreadContext:
    Pipe = staticmethod(Pipe)
    Process = ThreadWorker


@pytest.fixture
def thread_workers(signals, monkeypatch):
    monkeypatch.setattr(workers.multiprocessing, 'get_context', lambda method: ThreadContext)
    made = []
    original = ThreadWorker.__init__

    def recorded(self, *args, **kwargs):
        original(self, *args, **kwargs)
        made.append(self)
    monkeypatch.setattr(ThreadWorker, '__init__', recorded)
    yield made
    for worker in made:
        worker.thread.join(5.0)
        os.close(worker.sentinel)
        assert not worker.thread.is_alive()


_FIRST_MAY_FINISH = threading.Event()


def _first_waits_for_the_last(item):
    """Item 0 returns only after item 3 has: the results come back out of order."""
    if item == 0:
        assert _FIRST_MAY_FINISH.wait(10.0)
    if item == 3:
        _FIRST_MAY_FINISH.set()
    return 10 * item


def test_results_come_in_the_order_of_the_items_whatever_order_they_finish_in(
        thread_workers):
    _FIRST_MAY_FINISH.clear()
    assert list(ordered_map(_first_waits_for_the_last, [0, 1, 2, 3, 4], 2)) == [
        0, 10, 20, 30, 40]
    assert len(thread_workers) == 2  # at most the count asked for
    assert [w.exitcode for w in thread_workers] == [0, 0]  # told to exit, they did
    assert list(ordered_map(abs, [-1], 8)) == [1]
    assert len(thread_workers) == 3  # one worker for one item


def _fails_on_two(item):
    if item == 2:
        raise ArithmeticError(f'item {item}')
    return item


def test_an_items_error_is_raised_in_its_place_after_the_earlier_results(thread_workers):
    results = ordered_map(_fails_on_two, [0, 1, 2, 3], 2)
    assert [next(results), next(results)] == [0, 1]
    with pytest.raises(ArithmeticError, match='^item 2$'):
        next(results)


class WorkerDies(BaseException):
    """Ends a stand-in worker in the middle of an item, as a killed process ends."""


def _dies_on_one(item):
    if item == 1:
        raise WorkerDies()
    return item


def test_a_worker_that_ends_holding_an_item_is_reported_not_waited_for(thread_workers):
    with pytest.raises(WorkerLost, match=r'^worker process \d+ ended \(exit code 1\) while '
                       r'computing item 1 of 3$'):
        list(ordered_map(_dies_on_one, [0, 1, 2], 2))

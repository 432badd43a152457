"""Tests of ``workers.ordered_map``: the process pool of ``flexlink sweep --simulate``.

Each test ends its pool and checks that no worker process is left; a worker that can no
longer act (stopped with SIGSTOP after its result, as a worker stuck in C code would be) must
not hold up the end, and a killed worker must be named, not waited for.
"""

import multiprocessing
import os
import signal
import threading
import time

import pytest

from flexlink_impedance_controller.experiments.workers import ordered_map, WorkerLost


@pytest.fixture(autouse=True)
def _default_sigterm():
    """SIGTERM has its default action in the test process, as in a program that imports
    ``ordered_map``: a worker forked with another handler (rclpy's of an earlier test's
    context, ``flexlink`` ``main``'s) would run it if terminated before its own reset."""
    previous = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


def _double(item):
    return 2 * item


def _fails_on_three(item):
    if item == 3:
        raise ValueError(f'item {item} refused')
    return item


def _killed_on_two(item):
    if item == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return item


def _stops_after_its_result(item):
    """Item 0: the worker stops itself (SIGSTOP) once it has returned; item 1 comes later.

    Two items on two workers: each worker holds one, so the stopped one holds none (a worker
    stopped while it computes is waited for, as any computation is).
    """
    if item == 0:
        def stop():
            time.sleep(0.2)
            os.kill(os.getpid(), signal.SIGSTOP)
        threading.Thread(target=stop, daemon=True).start()
    else:
        time.sleep(1.0)  # the first worker is stopped before the last result, mostly
    return item


def _pid(_):
    return os.getpid()


def _no_workers_left():
    return [p for p in multiprocessing.active_children() if p.exitcode is None]


@pytest.mark.parametrize('workers', [1, 2, 5])
def test_results_in_the_order_of_the_items(workers):
    assert list(ordered_map(_double, range(7), workers)) == [0, 2, 4, 6, 8, 10, 12]
    assert _no_workers_left() == []
    assert list(ordered_map(_double, [], workers)) == []


def test_the_items_are_spread_over_the_workers():
    pids = set(ordered_map(_pid, range(40), 2))
    assert os.getpid() not in pids and 1 <= len(pids) <= 2


def test_an_exception_of_the_function_is_raised_in_order():
    results = ordered_map(_fails_on_three, range(6), 2)
    assert [next(results) for _ in range(3)] == [0, 1, 2]
    with pytest.raises(ValueError, match='item 3 refused'):
        next(results)
    assert _no_workers_left() == []


def test_a_killed_worker_is_named_not_waited_for():
    with pytest.raises(WorkerLost, match=r'ended \(exit code -9\) while computing item 2'):
        list(ordered_map(_killed_on_two, range(5), 2))
    assert _no_workers_left() == []


def test_a_worker_that_cannot_act_does_not_hold_up_the_end():
    """multiprocessing.Pool waits for ever on such a worker; here it is killed after the grace."""
    assert list(ordered_map(_stops_after_its_result, range(2), 2, grace_s=0.5)) == [0, 1]
    assert _no_workers_left() == []


def _slow(item):
    if item > 0:
        time.sleep(60.0)
    return item


def test_a_closed_generator_ends_its_workers_at_once():
    """An interruption (here: the generator closed) does not wait for the items computing."""
    results = ordered_map(_slow, range(4), 2, grace_s=30.0)
    assert next(results) == 0
    workers = multiprocessing.active_children()
    results.close()
    assert _no_workers_left() == []
    # The worker computing item 1 (60 s) is ended by SIGTERM, not by the SIGKILL after the
    # grace, nor after its item; the idle one (item 0 returned, the next not yet sent) by the
    # SIGTERM or by the stop message, whichever it meets first.
    codes = sorted(p.exitcode for p in workers)
    assert codes in ([-signal.SIGTERM, -signal.SIGTERM], [-signal.SIGTERM, 0]), codes


def test_bad_worker_count_is_refused():
    with pytest.raises(ValueError, match='workers must be an integer >= 1, found 0'):
        list(ordered_map(_double, range(3), 0))

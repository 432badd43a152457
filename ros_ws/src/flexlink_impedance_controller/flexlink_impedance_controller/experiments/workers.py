"""Worker processes that never outlive an interruption, nor the end of their work (no rclpy).

``flexlink sweep --simulate`` runs its chunks on :func:`ordered_map`: forked workers, one
pipe each, with no step after the last result that can wait for ever (see its Notes).

``flexlink tune`` searches and confirms in processes. Ctrl-C in a terminal reaches the whole
process group: the workers ignore SIGINT (no traceback from each of them) and the main
process, which handles it, ends them at once (SIGTERM, then SIGKILL) with every further signal
ignored while it does, so a second Ctrl-C during the shutdown cannot leave the pool waiting on
workers that still run their tasks. The command then exits 130.
"""

from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
import multiprocessing
from multiprocessing.connection import wait
import os
import signal
import time
from typing import Any, Callable, Iterable, Iterator, Sequence

__all__ = ['process_pool', 'stop_workers', 'ordered_map', 'WorkerLost', 'SHUTDOWN_GRACE_S']

#: Wall time the workers of :func:`ordered_map` have to exit once told to, before SIGKILL [s].
SHUTDOWN_GRACE_S = 2.0


def _start_worker(initializer, initargs):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process ends the workers
    if initializer is not None:
        initializer(*initargs)


def stop_workers(processes: Iterable[Any], grace_s: float = 2.0) -> None:
    """End ``processes`` now: SIGTERM, then SIGKILL after ``grace_s`` [s].

    SIGINT and SIGTERM are ignored in this process meanwhile (the caller is already
    stopping; a further signal must not interrupt the cleanup).
    """
    handled = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in handled}
    try:
        processes = [p for p in processes if p.is_alive()]
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(grace_s)
            if process.is_alive():
                process.kill()
                process.join()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def process_pool(workers: int, initializer: Callable[..., object] | None = None,
                 initargs: Sequence[Any] = ()) -> Iterator[ProcessPoolExecutor]:
    """A ``ProcessPoolExecutor`` of ``workers`` forked processes that an exception ends.

    On any exception in the block (``KeyboardInterrupt`` first of all) the workers are
    stopped at once (:func:`stop_workers`; the pool fails its pending tasks); otherwise the pool
    shuts down normally.
    """
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context('fork'),
                               initializer=_start_worker, initargs=(initializer, initargs))
    try:
        yield pool
    except BaseException:
        processes = list((getattr(pool, '_processes', None) or {}).values())
        stop_workers(processes)
        pool.shutdown(wait=False)
        raise
    pool.shutdown(wait=True)


class WorkerLost(RuntimeError):
    """A worker process of :func:`ordered_map` ended before it returned its item's result."""


def _serve(connection, function, initializer, initargs):
    """A worker of :func:`ordered_map`: items in, ``(index, ok, value)`` out, then exit.

    SIGTERM is the default action again (a handler inherited from the command, which runs
    only when the interpreter gets control back, must not keep a worker alive), SIGINT is
    the main process's to handle. The worker leaves through ``os._exit``: no finalizer,
    thread join or flush of the interpreter's exit runs in it.
    """
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    code = 0
    try:
        if initializer is not None:
            initializer(*initargs)
        while True:
            task = connection.recv()
            if task is None:
                break
            index, item = task
            try:
                answer = (index, True, function(item))
            except Exception as error:  # the main process raises it
                answer = (index, False, error)
            try:
                connection.send(answer)
            except Exception as error:  # a result or an error that does not pickle
                connection.send((index, False, RuntimeError(
                    f'the result of item {index} cannot be sent back: {error}')))
    except BaseException:  # EOF (the main process is gone), a failed initializer
        code = 1
    finally:
        os._exit(code)


def _end(processes, connections, grace_s, at_once=False):
    """Tell every worker to exit, SIGKILL those still alive after ``grace_s`` [s].

    With ``at_once`` (an exception, an interruption) the workers are sent SIGTERM first: a
    worker still computing ends now instead of after its item. Bounded in every case:
    nothing here waits on a worker for longer than the grace (a worker that is stopped,
    stuck in C code or ignoring signals is killed).
    """
    handled = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in handled}
    try:
        for connection in connections:
            try:
                connection.send(None)  # a few bytes into an emptied pipe: never blocks
            except (OSError, ValueError):
                pass
        if at_once:
            for process in processes:
                if process.exitcode is None:
                    process.terminate()  # the default action in the workers: they end
        deadline = time.monotonic() + grace_s
        alive = [p for p in processes if p.exitcode is None]
        while alive:
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            wait([p.sentinel for p in alive], left)
            alive = [p for p in alive if p.exitcode is None]
        for process in alive:
            process.kill()  # SIGKILL: also a stopped process or one blocked in the kernel
        for process in processes:
            process.join(grace_s)
        for connection in connections:
            connection.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def ordered_map(function: Callable[..., Any], items: Sequence[Any], workers: int,
                initializer: Callable[..., object] | None = None, initargs: Sequence[Any] = (),
                grace_s: float = SHUTDOWN_GRACE_S) -> Iterator[Any]:
    """``function(item)`` of every item on ``workers`` forked processes, yielded in order.

    Parameters
    ----------
    function : callable
        Module-level function of one item (runs in a worker; its result is pickled back).
    items : sequence
        Picklable items.
    workers : int
        Worker processes (>= 1; at most one per item is started).
    initializer : callable, optional
        ``initializer(*initargs)`` once in each worker before its first item.
    grace_s : float
        Wall time the workers have to exit at the end before they are killed [s].

    Yields
    ------
    object
        The results, in the order of ``items``.

    Raises
    ------
    WorkerLost
        A worker process ended while it held an item (killed, crashed): raised at once,
        never waited for.
    Exception
        The exception ``function`` raised for an item (in the order of the items).

    Notes
    -----
    Each worker has its own pipe: an item goes to an idle worker, the main process waits on
    the pipes and on the processes' sentinels together, so a dead worker is noticed at once
    (``multiprocessing.Pool`` would wait for its lost task for ever). After the last result
    the workers are told to exit, on any exception (``KeyboardInterrupt``, a closed
    generator) they are sent SIGTERM too, and any still alive after ``grace_s`` is killed:
    unlike ``Pool.terminate``, which waits without a
    bound on a shared queue lock and on every worker to act on SIGTERM, no step of the
    shutdown can wait for ever.
    """
    items = list(items)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f'workers must be an integer >= 1, found {workers!r}')
    if not items:
        return
    context = multiprocessing.get_context('fork')
    processes, connections = [], []
    finished = False
    try:
        for _ in range(min(workers, len(items))):
            mine, theirs = context.Pipe()
            process = context.Process(target=_serve, daemon=True,
                                      args=(theirs, function, initializer, initargs))
            process.start()
            theirs.close()
            processes.append(process)
            connections.append(mine)
        idle = list(range(len(processes)))[::-1]
        busy = {}  # worker -> index of its item
        done = {}  # index -> (ok, value), waiting for the earlier items
        sent = returned = 0
        while returned < len(items):
            while idle and sent < len(items):
                worker = idle.pop()
                connections[worker].send((sent, items[sent]))
                busy[worker] = sent
                sent += 1
            watched: dict[Any, int] = {}
            for worker in busy:
                watched[connections[worker]] = worker
                watched[processes[worker].sentinel] = worker
            for ready in wait(list(watched)):
                worker = watched[ready]
                if worker not in busy:
                    continue  # its pipe and its sentinel both ready: handled once
                connection = connections[worker]
                try:
                    answer = connection.recv() if connection.poll() else None
                except (EOFError, OSError):
                    answer = None
                if answer is None:
                    process = processes[worker]
                    process.join(grace_s)
                    raise WorkerLost(f'worker process {process.pid} ended (exit code '
                                     f'{process.exitcode}) while computing item '
                                     f'{busy[worker]} of {len(items)}')
                index, ok, value = answer
                done[index] = (ok, value)
                del busy[worker]
                idle.append(worker)
            while returned in done:
                ok, value = done.pop(returned)
                returned += 1
                if not ok:
                    raise value
                yield value
        finished = True
    finally:
        _end(processes, connections, grace_s, at_once=not finished)

"""Worker processes that never outlive an interruption (no rclpy).

``flexlink tune`` searches and confirms in processes. Ctrl-C in a terminal reaches the whole
process group: the workers ignore SIGINT (no traceback from each of them) and the main
process, which handles it, ends them at once (SIGTERM, then SIGKILL) with every further signal
ignored while it does, so a second Ctrl-C during the shutdown cannot leave the pool waiting on
workers that still run their tasks. The command then exits 130.
"""

from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
import multiprocessing
import signal

__all__ = ['process_pool', 'stop_workers']


def _start_worker(initializer, initargs):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process ends the workers
    if initializer is not None:
        initializer(*initargs)


def stop_workers(processes, grace_s=2.0):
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
def process_pool(workers, initializer=None, initargs=()):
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

"""One BLAS thread per process for flexlink's small matrices.

The plant and the controller work on vectors of about a dozen entries and matrices of about
14 x 14. A multi-threaded BLAS gains nothing at that size, and its idle worker threads cost
the whole machine's cores: measured on 2 cores, ``flexlink sweep --simulate`` with 400 points
took 35.9 s wall (57 s of CPU) with OpenBLAS's default threads and 8.5 s (12 s of CPU) with
one thread per worker process, and one 14 x 14 ``scipy.linalg.expm`` (as the plant calls it
to locate a contact) took 2.1 ms instead of 46 us while other jobs kept the cores busy.
Setting ``OPENBLAS_NUM_THREADS`` only works before NumPy is first imported, threadpoolctl's
limit only on the libraries already loaded: :func:`one_blas_thread` does both, so that it works
at any time, in this process (also for NumPy and SciPy imported after it, as ``flexlink``'s
subcommands import them when they run) and in the workers it forks or starts later.
``flexlink`` and the computing nodes (through ``executors.run_node``) call it first.
"""

import os

from threadpoolctl import threadpool_limits

__all__ = ['one_blas_thread']


def one_blas_thread() -> None:
    """Limit every BLAS library of this process to one thread (for good).

    Those loaded already through threadpoolctl, those loaded later (and in child processes)
    through ``OPENBLAS_NUM_THREADS``, which OpenBLAS reads when it is loaded.
    """
    os.environ['OPENBLAS_NUM_THREADS'] = '1'
    threadpool_limits(limits=1, user_api='blas')

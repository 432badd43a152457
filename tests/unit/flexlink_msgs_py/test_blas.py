"""One BLAS thread per flexlink process, and in the workers its sweeps fork."""


import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from flexlink_msgs_py.blas import one_blas_thread


def _blas_threads():
    np.ones((20, 20)) @ np.ones((20, 20))  # make sure BLAS is loaded
    return sorted({entry['num_threads'] for entry in threadpool_info()
                   if entry['user_api'] == 'blas'})


def test_one_blas_thread_limits_this_process():
    with threadpool_limits(limits=2, user_api='blas'):
        one_blas_thread()
        assert _blas_threads() == [1]

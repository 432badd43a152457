"""One BLAS thread per flexlink process, and in the workers its sweeps fork."""

import multiprocessing

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from flexlink_impedance_controller.experiments import simulated_sweep as simsweep
from flexlink_impedance_controller.experiments import stability_map as sweep
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_plant.model import PAPER_BEAM


def _blas_threads():
    np.ones((20, 20)) @ np.ones((20, 20))  # make sure BLAS is loaded
    return sorted({entry['num_threads'] for entry in threadpool_info()
                   if entry['user_api'] == 'blas'})


def _initialised_child_threads(initializer, initargs):
    """BLAS threads of a forked pool worker after ``initializer`` ran in it."""
    context = multiprocessing.get_context('fork')
    with context.Pool(1, initializer=initializer, initargs=initargs) as pool:
        return pool.apply(_blas_threads)


@pytest.mark.parametrize('initializer, initargs', [
    (simsweep._init_worker, (None, None, None)),
    (sweep._init_worker, (PAPER_BEAM, ControllerSettings.defaults(), 4, (1000.0,))),
], ids=['simulated sweep', 'linear sweep'])
def test_sweep_workers_run_one_blas_thread_whatever_their_parent(initializer, initargs):
    with threadpool_limits(limits=2, user_api='blas'):
        parent = _blas_threads()
        assert _initialised_child_threads(initializer, initargs) == [1]
    assert parent  # BLAS was found at all

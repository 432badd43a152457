"""The guard of tests/unit refuses each kind of process (tests/unit/conftest.py)."""

import multiprocessing
import subprocess
import sys

import pytest

from unit.conftest import ProcessInUnitTest


def test_a_subprocess_is_refused():
    with pytest.raises(ProcessInUnitTest, match='starts a subprocess'):
        subprocess.run([sys.executable, '-c', 'pass'])


def test_a_worker_process_is_refused():
    with pytest.raises(ProcessInUnitTest, match='starts a worker process'):
        multiprocessing.get_context('spawn').Process(target=print).start()


def test_an_rclpy_context_is_refused():
    rclpy = pytest.importorskip('rclpy')
    with pytest.raises(ProcessInUnitTest, match='starts an rclpy context'):
        rclpy.init(context=rclpy.Context())

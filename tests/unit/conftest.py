"""Unit tests start no process: no subprocess, no worker process, no rclpy context.

Each of those is refused here with the test's name, so a unit test that needs one is moved to
``tests/graph`` or ``tests/system`` instead of slowing ``make test-fast`` down unseen.
"""

import multiprocessing.process
import subprocess

import pytest


class ProcessInUnitTest(AssertionError):
    """A unit test tried to start a process."""


@pytest.fixture(autouse=True)
def _no_process(monkeypatch, request):
    def refuse(what):
        def refused(*args, **kwargs):
            raise ProcessInUnitTest(f'{request.node.nodeid} starts {what}: unit tests start no '
                                    'process (move it to tests/graph or tests/system)')
        return refused
    monkeypatch.setattr(subprocess.Popen, '_execute_child', refuse('a subprocess'))
    monkeypatch.setattr(multiprocessing.process.BaseProcess, 'start', refuse('a worker process'))
    try:
        from rclpy.context import Context
    except ImportError:  # pragma: no cover - rclpy is installed with the project
        pass
    else:
        monkeypatch.setattr(Context, 'init', refuse('an rclpy context'))
    yield

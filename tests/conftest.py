"""Test-session isolation and the three kinds of test.

Every test run gets its own ROS domain, on localhost only: set before any test imports rclpy,
so the test's own nodes and every node process it starts (they inherit the environment) live
in a domain no other run on this machine uses.

``tests/unit`` mirrors the packages' modules and starts no process (its conftest refuses one);
``tests/graph`` starts nodes or ``flexlink run`` (marker ``graph``); ``tests/system`` runs
packaging, lint, fuzz, the docs' commands and command-line processes (marker ``system``).
``tests/support`` holds what they share (the graph driver, the lockstep stand-ins, references).
"""

import os
from pathlib import Path

import pytest

# A domain id derived from the process id keeps two concurrent runs on one machine apart;
# 1..100 stays inside the range Fast DDS maps to valid ports.
os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
_SESSION_DOMAIN = os.environ['ROS_DOMAIN_ID']
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
os.environ.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '1')
# One BLAS thread, here and in every process a test starts (flexlink_msgs_py.blas says why).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


_KIND_MARKERS = {'graph': pytest.mark.graph, 'system': pytest.mark.system}


def pytest_collection_modifyitems(config, items):
    """Mark every test by its folder: ``tests/graph`` -> graph, ``tests/system`` -> system."""
    root = Path(__file__).resolve().parent
    for item in items:
        try:
            kind = Path(item.fspath).resolve().relative_to(root).parts[0]
        except ValueError:
            continue
        if kind in _KIND_MARKERS:
            item.add_marker(_KIND_MARKERS[kind])


@pytest.fixture
def graph():
    """A :class:`rosgraph.RosGraph` for the test; its node processes are stopped afterwards."""
    from support.rosgraph import RosGraph
    graph = RosGraph()
    yield graph
    graph.close()


@pytest.fixture(autouse=True)
def _session_domain_kept():
    """The session's domain is the one scheme: a test gives a process of its own another
    domain through that process's ``env=``, never by changing it for the tests after it."""
    yield
    assert os.environ.get('ROS_DOMAIN_ID') == _SESSION_DOMAIN, (
        f'ROS_DOMAIN_ID is {os.environ.get("ROS_DOMAIN_ID")!r} after the test, expected the '
        f"session's {_SESSION_DOMAIN!r}")


@pytest.fixture
def bad_laws(tmp_path, monkeypatch):
    """A module ``badlaws`` (and ``broken``, which fails to import) on the path, also for
    the subprocesses (PYTHONPATH)."""
    folder = tmp_path / 'laws'
    folder.mkdir()
    from support.laws import BAD_LAWS
    (folder / 'badlaws.py').write_text(BAD_LAWS)
    (folder / 'broken.py').write_text('import math\nraise ImportError("needs a GPU")\n')
    monkeypatch.syspath_prepend(str(folder))
    path = os.environ.get('PYTHONPATH')
    monkeypatch.setenv('PYTHONPATH', str(folder) + (os.pathsep + path if path else ''))
    return folder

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
import signal

import pytest


def _session_domain_id():
    """The domain of this test process, in 1..100 (the range Fast DDS maps to valid ports).

    A plain run: from the process id, which keeps two concurrent runs on one machine apart.
    A pytest-xdist worker (``gw<N>``): ``N`` added to a number of the whole session (its run
    id, the same in every worker), so no two workers of a session ever share a domain.
    """
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')
    if worker.startswith('gw') and worker[2:].isdigit():
        session = int(os.environ.get('PYTEST_XDIST_TESTRUNUID', '0') or '0', 16)
        return 1 + (session + int(worker[2:])) % 100
    return 1 + os.getpid() % 100


os.environ['ROS_DOMAIN_ID'] = str(_session_domain_id())
_SESSION_DOMAIN = os.environ['ROS_DOMAIN_ID']
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
os.environ.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '1')
# One BLAS thread, here and in every process a test starts (flexlink_msgs_py.blas says why).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


_KIND_MARKERS = {'graph': pytest.mark.graph, 'system': pytest.mark.system}


#: Under pytest-xdist the folders run in this order (the long tests first, so that the
#: short ones fill the workers at the end); a plain run keeps pytest's own order.
_XDIST_FOLDER_ORDER = ('graph', 'system', 'unit')


def _kind(item, root):
    try:
        return Path(item.fspath).resolve().relative_to(root).parts[0]
    except ValueError:
        return ''


def _module_scoped(item):
    """Whether the test uses a fixture shared by its module (one run serving several tests)."""
    info = getattr(item, '_fixtureinfo', None)
    return info is not None and any(
        definition.scope in ('module', 'package', 'session')
        for definitions in info.name2fixturedefs.values() for definition in definitions)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Mark every test by its folder: ``tests/graph`` -> graph, ``tests/system`` -> system.

    Under pytest-xdist (``make test``: ``--dist loadgroup``) the tests of a module that shares
    a module-scoped fixture are one group (``xdist_group``), run by one worker, so the shared
    run is made once; every other test goes to whichever worker is free.
    """
    root = Path(__file__).resolve().parent
    kinds = {}
    for item in items:
        kind = kinds[item] = _kind(item, root)
        if kind in _KIND_MARKERS:
            item.add_marker(_KIND_MARKERS[kind])
    if not os.environ.get('PYTEST_XDIST_WORKER'):
        return
    shared = {item.module.__name__ for item in items
              if getattr(item, 'module', None) is not None and _module_scoped(item)}
    for item in items:
        module = getattr(item, 'module', None)
        if module is not None and module.__name__ in shared:
            item.add_marker(pytest.mark.xdist_group(module.__name__))
    order = {kind: rank for rank, kind in enumerate(_XDIST_FOLDER_ORDER)}
    items.sort(key=lambda item: order.get(kinds[item], len(order)))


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


@pytest.fixture(autouse=True)
def _signal_handlers_kept():
    """SIGINT and SIGTERM are handled after a test as before it: a command run in the test
    process (``flexlink`` ``main`` installs its handlers) must not leave its handler to the
    tests after it, nor to the processes they fork."""
    handled = (signal.SIGINT, signal.SIGTERM)
    before = {sig: signal.getsignal(sig) for sig in handled}
    yield
    for sig, handler in before.items():
        if signal.getsignal(sig) is not handler and handler is not None:
            signal.signal(sig, handler)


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

"""Test-session isolation: every test run gets its own ROS domain, on localhost only.

Set before any test imports rclpy, so the test's own nodes and every node process it starts
(they inherit the environment) live in a domain no other run on this machine uses.
"""

import os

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

"""Where a Foxglove server listens by default (``foxglove/defaults.py``)."""

import ipaddress

from flexlink_msgs_py.foxglove.defaults import DEFAULT_HOST, DEFAULT_PORT
from flexlink_msgs_py.foxglove.stream import check_port, host_warning


def test_the_default_host_is_loopback_and_needs_no_warning():
    assert ipaddress.ip_address(DEFAULT_HOST).is_loopback
    assert host_warning(DEFAULT_HOST) is None
    assert host_warning('0.0.0.0')  # not vacuous: another address is warned about


def test_the_default_port_is_the_protocols_and_accepted():
    assert DEFAULT_PORT == 8765
    check_port(DEFAULT_PORT)

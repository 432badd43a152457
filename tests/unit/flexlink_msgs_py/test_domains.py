"""Tests of the ROS domain reservations (domains.py), on lock files of a private folder."""

import os
import tempfile

import pytest

from flexlink_msgs_py import domains
from flexlink_msgs_py.domains import DomainError, reserve_domain


@pytest.fixture(autouse=True)
def _private_locks(monkeypatch, tmp_path):
    # the lock files of the runs on this machine are left alone
    monkeypatch.setattr(tempfile, 'tempdir', str(tmp_path))
    yield tmp_path


def test_a_reserved_id_is_refused_until_released(_private_locks):
    with reserve_domain(7) as first:
        assert first.domain_id == 7
        lock = _private_locks / 'flexlink-ros-domain-7.lock'
        assert lock.read_text() == f'{os.getpid()}\n'
        with pytest.raises(DomainError, match='ROS domain 7 is reserved by another flexlink run'):
            reserve_domain(7)
        other = reserve_domain(8)
        assert other.domain_id == 8
        other.close()
        other.close()  # closing twice is harmless
    again = reserve_domain(7)
    assert again.domain_id == 7
    again.close()


def test_the_search_starts_where_asked_and_wraps_around():
    held = [reserve_domain(start=0), reserve_domain(start=0)]
    assert [r.domain_id for r in held] == [1, 2]
    held.append(reserve_domain(start=100))  # index 100 of the pool 1..101
    assert held[-1].domain_id == 101
    held.append(reserve_domain(start=100))  # 101, 1, 2 taken: 3
    assert held[-1].domain_id == 3
    for reservation in held:
        reservation.close()


def test_a_full_pool_is_refused_naming_it(monkeypatch):
    monkeypatch.setattr(domains, 'DOMAIN_POOL', range(1, 3))
    held = [reserve_domain(start=0), reserve_domain(start=1)]
    assert sorted(r.domain_id for r in held) == [1, 2]
    with pytest.raises(DomainError, match='every ROS domain of 1 to 2 is reserved'):
        reserve_domain()
    for reservation in held:
        reservation.close()


@pytest.mark.parametrize('domain_id', [True, -1, 233, 1.5, '3'])
def test_an_id_outside_the_ros_range_is_refused(domain_id):
    with pytest.raises(DomainError, match=r'must be an integer in \[0, 232\]'):
        reserve_domain(domain_id)

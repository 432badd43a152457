"""ROS domains reserved for one graph each, so that concurrent runs never mix (no rclpy).

``flexlink run`` starts each run's graph in a ROS domain of its own: no message, parameter
service, ``/clock``, ``/rosout`` or discovery traffic of another graph reaches it, whatever its
topic names. A domain is reserved with an exclusive lock on a file in the system's temporary
folder (``flexlink-ros-domain-<id>.lock``); the lock is released when the reservation is closed
or the process ends in any way, so a killed run never leaves a domain taken.

The pool is 1 to 101: the ids Fast DDS maps to ports below the Linux ephemeral range
(domain 0, the default, is left to the user's other graphs).
"""

import errno
import fcntl
import os
from pathlib import Path
from typing import IO
import tempfile

from flexlink_msgs_py.errors import InputError

__all__ = ['DomainReservation', 'reserve_domain', 'DOMAIN_POOL', 'DomainError']

#: Domain ids a reservation may take.
DOMAIN_POOL = range(1, 102)


class DomainError(InputError):
    """No domain could be reserved."""


class DomainReservation:
    """An exclusively reserved ROS domain id; use as a context manager.

    Attributes
    ----------
    domain_id : int
    """

    def __init__(self, domain_id: int, handle: IO[str] | None) -> None:
        self.domain_id = domain_id
        self._handle = handle

    def close(self) -> None:
        """Release the domain."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def __enter__(self) -> 'DomainReservation':
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _lock_path(domain_id: int) -> Path:
    return Path(tempfile.gettempdir()) / f'flexlink-ros-domain-{domain_id}.lock'


def _try_lock(domain_id: int) -> IO[str] | None:
    handle = open(_lock_path(domain_id), 'a+')
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        handle.close()
        if error.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            return None
        raise
    handle.truncate(0)
    handle.write(f'{os.getpid()}\n')
    handle.flush()
    return handle


def reserve_domain(domain_id: int | None = None, start: int | None = None
                   ) -> 'DomainReservation':
    """Reserve a ROS domain id for one graph.

    Parameters
    ----------
    domain_id : int, optional
        This id (refused when another reservation holds it); default: the first free one of
        :data:`DOMAIN_POOL`, searched from ``start``.
    start : int, optional
        Where the search begins (default: spread by process id, so that concurrent runs do
        not all contend for the same ids).

    Returns
    -------
    DomainReservation

    Raises
    ------
    DomainError
        When the id is taken, or every id of the pool is.
    """
    if domain_id is not None:
        if isinstance(domain_id, bool) or not isinstance(domain_id, int) or \
                not 0 <= domain_id <= 232:
            raise DomainError(f'ROS domain id {domain_id!r} refused: must be an integer in '
                              '[0, 232]')
        handle = _try_lock(domain_id)
        if handle is None:
            raise DomainError(f'ROS domain {domain_id} is reserved by another flexlink run')
        return DomainReservation(domain_id, handle)
    ids = list(DOMAIN_POOL)
    first = (os.getpid() if start is None else start) % len(ids)
    for domain in ids[first:] + ids[:first]:
        handle = _try_lock(domain)
        if handle is not None:
            return DomainReservation(domain, handle)
    raise DomainError(f'every ROS domain of {DOMAIN_POOL.start} to {DOMAIN_POOL.stop - 1} is '
                      'reserved by another flexlink run')

"""Service calls that survive a lost response.

A client's ``service_is_ready()`` tells that the client has discovered the server. It does
not tell that the server has discovered the client's response reader. Fast DDS's server
waits for that reader for the response writer's ``max_blocking_time`` (100 ms with the
services' default QoS) and then drops the response: the server's log says ``failed to send
response (timeout)`` and the client's future never completes. On two busy cores, discovery
takes longer than that now and then, and a run or a test waited forever on a parameter
service that had answered.

Every request flexlink sends is idempotent (reading parameters, or setting a node's
parameters to given values: setting the same values again changes nothing), so the remedy
is to send it again. :class:`RetriedCall` sends a request, and sends it again when no
response came within ``retry_after_s``; the first response completes it, and a response to
an abandoned request is dropped (the client forgets that request). After ``attempts``
requests it gives up with a message that names the service.

The class is driven by :meth:`RetriedCall.poll`, from a node's wall timer or from a spin
loop: it creates no timer of its own.
"""

import time
from typing import Any, Callable, Optional, Protocol

__all__ = ['RetriedCall', 'RETRY_AFTER_S', 'ATTEMPTS']

#: Wall time without a response after which a request is sent again [s].
RETRY_AFTER_S = 1.0

#: Requests sent before a call gives up.
ATTEMPTS = 30


class ServiceClient(Protocol):
    """What :class:`RetriedCall` uses of an rclpy ``Client`` (for type checkers)."""

    @property
    def service_name(self) -> str: ...

    def call_async(self, request: Any) -> Any: ...

    def remove_pending_request(self, future: Any) -> None: ...


class RetriedCall:
    """One request to a service, sent again until a response comes.

    Parameters
    ----------
    client : rclpy.client.Client
        The client (``call_async``, ``remove_pending_request`` and ``service_name`` are
        used).
    request
        The request; it must be idempotent.
    on_response : callable
        Called once, with the response, when the first response comes.
    on_failure : callable, optional
        Called once, with a one-line reason, when ``attempts`` requests got no response.
    retry_after_s : float
        [s] of wall time without a response before the request is sent again.
    attempts : int
        Requests sent before giving up.
    clock : callable
        Wall clock in seconds (:func:`time.monotonic`; a test passes its own).
    """

    def __init__(self, client: 'ServiceClient', request: Any, on_response: Callable[[Any], object],
                 on_failure: Optional[Callable[[str], None]] = None,
                 retry_after_s: float = RETRY_AFTER_S, attempts: int = ATTEMPTS,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not retry_after_s > 0:
            raise ValueError(f'retry_after_s must be > 0 s, found {retry_after_s!r}')
        if int(attempts) != attempts or attempts < 1:
            raise ValueError(f'attempts must be an integer >= 1, found {attempts!r}')
        self._client = client
        self._request = request
        self._on_response = on_response
        self._on_failure = on_failure
        self._retry_after_s = float(retry_after_s)
        self._attempts = int(attempts)
        self._clock = clock
        #: Requests sent so far.
        self.sent = 0
        #: Whether the call is over (answered, or given up).
        self.done = False
        #: The reason it gave up, or None.
        self.failure: Optional[str] = None
        self._pending: Any = None  # the future of the request in flight
        self._sent_at = 0.0
        self._send()

    @property
    def service(self) -> str:
        """The service's name."""
        return self._client.service_name

    def _send(self) -> None:
        self.sent += 1
        self._sent_at = self._clock()
        pending = self._client.call_async(self._request)
        self._pending = pending
        pending.add_done_callback(self._answered)

    def _answered(self, future: Any) -> None:
        if self.done or future is not self._pending or future.cancelled():
            return
        self.done = True
        self._on_response(future.result())

    def poll(self) -> bool:
        """Send the request again when due, or give up after the last one; return ``done``."""
        if self.done:
            return True
        if self._clock() - self._sent_at < self._retry_after_s:
            return False
        # The client forgets the abandoned request: a late response to it is dropped.
        self._client.remove_pending_request(self._pending)
        if self.sent < self._attempts:
            self._send()
            return False
        self.done = True
        self.failure = (f'{self.service}: no response to {self.sent} requests sent '
                        f'{self._retry_after_s:g} s apart')
        if self._on_failure is not None:
            self._on_failure(self.failure)
        return True

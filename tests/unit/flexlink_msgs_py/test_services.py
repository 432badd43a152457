"""RetriedCall: a service request sent again when its response is lost (no graph)."""

import pytest

from flexlink_msgs_py.services import RetriedCall


class _Future:
    """The part of rclpy's Future that RetriedCall uses."""

    def __init__(self):
        self._result = None
        self._done = False
        self._callbacks = []

    def cancelled(self):
        return False

    def result(self):
        return self._result

    def add_done_callback(self, callback):
        self._callbacks.append(callback)

    def set_result(self, result):
        self._result, self._done = result, True
        for callback in self._callbacks:
            callback(self)


class _Client:
    """A client whose requests stay pending until the test answers one."""

    service_name = '/impedance_controller/get_parameters'

    def __init__(self):
        self.sent = []      # (request, future), in order
        self.pending = []   # futures the client still waits on

    def call_async(self, request):
        future = _Future()
        self.sent.append((request, future))
        self.pending.append(future)
        return future

    def remove_pending_request(self, future):
        self.pending.remove(future)

    def answer(self, index, response):
        """The response to the index-th request; dropped when the client forgot it."""
        future = self.sent[index][1]
        if future in self.pending:
            self.pending.remove(future)
            future.set_result(response)


class _Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _call(client, clock, **kwargs):
    responses, failures = [], []
    call = RetriedCall(client, 'request', responses.append, failures.append, clock=clock,
                       **kwargs)
    return call, responses, failures


def test_a_prompt_response_completes_the_call_with_one_request():
    client, clock = _Client(), _Clock()
    call, responses, failures = _call(client, clock, retry_after_s=1.0)
    assert len(client.sent) == 1
    client.answer(0, 'first')
    assert call.done and responses == ['first'] and failures == []
    clock.now += 5.0
    assert call.poll() and len(client.sent) == 1


def test_a_lost_response_is_requested_again_and_a_late_one_is_dropped():
    client, clock = _Client(), _Clock()
    call, responses, failures = _call(client, clock, retry_after_s=1.0, attempts=5)
    clock.now += 0.999
    assert not call.poll() and len(client.sent) == 1  # not due yet
    clock.now += 0.002
    assert not call.poll()
    assert [request for request, _ in client.sent] == ['request', 'request']
    assert client.pending == [client.sent[1][1]]  # the first request abandoned
    client.answer(0, 'late answer to the first request')
    assert responses == [] and not call.done
    client.answer(1, 'second')
    assert responses == ['second'] and call.done and failures == []


def test_it_gives_up_after_the_last_attempt_naming_the_service():
    client, clock = _Client(), _Clock()
    call, responses, failures = _call(client, clock, retry_after_s=0.5, attempts=3)
    for _ in range(3):
        clock.now += 0.5
        call.poll()
    assert call.done and responses == [] and len(client.sent) == 3
    assert failures == ['/impedance_controller/get_parameters: no response to 3 requests '
                        'sent 0.5 s apart']
    assert call.failure == failures[0] and client.pending == []
    clock.now += 10.0
    assert call.poll() and len(client.sent) == 3 and len(failures) == 1


@pytest.mark.parametrize('kwargs, message', [
    ({'retry_after_s': 0.0}, 'retry_after_s must be > 0 s, found 0.0'),
    ({'attempts': 0}, 'attempts must be an integer >= 1, found 0'),
    ({'attempts': 1.5}, 'attempts must be an integer >= 1, found 1.5'),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RetriedCall(_Client(), 'request', print, **kwargs)

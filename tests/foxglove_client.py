"""A Foxglove WebSocket protocol client for the tests, written from the published protocol.

The protocol (``foxglove.websocket.v1``, served by foxglove-sdk under the name
``foxglove.sdk.v1``): the server sends JSON text frames (``serverInfo``, ``advertise``,
``unadvertise``, ``status``, ...) and binary frames whose first byte is the opcode: ``0x01``
message data (uint32 subscription id, uint64 log time [ns], payload), ``0x02`` time (uint64
[ns]); every integer little-endian. The client sends JSON: ``subscribe`` with
``subscriptions: [{id, channelId}]``, ``unsubscribe`` with ``subscriptionIds``.

Nothing here comes from the server's code: this is the other side of the wire, so a test
through it checks what any client sees.
"""

import json
import struct
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

__all__ = ['FoxgloveClient', 'SUBPROTOCOL', 'MESSAGE_DATA', 'TIME']

SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 0x01
TIME = 0x02


class FoxgloveClient:
    """One connection; frames are read only by :meth:`poll` (a test can stall it at will).

    Attributes
    ----------
    server_info : dict or None
    channels : dict
        Channel id -> advertised channel (``topic``, ``encoding``, ``schemaName``, ...).
    statuses : list of dict
        ``status`` messages received.
    messages : list of (int, int, bytes)
        ``(subscription id, log time [ns], payload)`` in arrival order.
    times : list of int
        Server times [ns] received.
    """

    def __init__(self, url, subprotocols=(SUBPROTOCOL,), timeout=10.0):
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.ws = connect(url, subprotocols=list(subprotocols), max_size=None,
                                  open_timeout=timeout)
                break
            except ConnectionRefusedError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.server_info = None
        self.channels = {}
        self.statuses = []
        self.messages = []
        self.times = []
        self.others = []
        self.closed = False
        self._next_id = 1
        self.subscriptions = {}  # subscription id -> channel id

    def send(self, payload):
        """Send a JSON object (dict) or raw text (str) as a text frame."""
        self.ws.send(payload if isinstance(payload, str) else json.dumps(payload))

    def poll(self, timeout=0.1) -> bool:
        """Read and handle one frame; False when none came within ``timeout`` [s]."""
        if self.closed:
            return False
        try:
            frame = self.ws.recv(timeout=timeout)
        except TimeoutError:
            return False
        except ConnectionClosed:
            self.closed = True
            return False
        if isinstance(frame, bytes):
            opcode = frame[0]
            if opcode == MESSAGE_DATA:
                subscription, log_time = struct.unpack_from('<IQ', frame, 1)
                self.messages.append((subscription, log_time, bytes(frame[13:])))
            elif opcode == TIME:
                self.times.append(struct.unpack_from('<Q', frame, 1)[0])
            else:
                self.others.append(frame)
            return True
        message = json.loads(frame)
        op = message.get('op')
        if op == 'serverInfo':
            self.server_info = message
        elif op == 'advertise':
            for channel in message['channels']:
                self.channels[channel['id']] = channel
        elif op == 'unadvertise':
            for channel_id in message['channelIds']:
                self.channels.pop(channel_id, None)
        elif op == 'status':
            self.statuses.append(message)
        else:
            self.others.append(message)
        return True

    def until(self, condition, timeout=30.0, what='condition'):
        """Poll until ``condition()`` holds; AssertionError after ``timeout`` [s]."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f'{what}: not within {timeout:g} s')
            self.poll(0.05)

    def drain(self, quiet=0.5, limit=60.0):
        """Poll until no frame came for ``quiet`` [s] (or ``limit`` [s] passed)."""
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline and self.poll(quiet):
            pass

    def channel_by_topic(self, topic):
        """The advertised channel of ``topic``."""
        return next(c for c in self.channels.values() if c['topic'] == topic)

    def subscribe(self, channel_ids):
        """Subscribe to ``channel_ids``; return {channel id: subscription id}."""
        made = {}
        for channel_id in channel_ids:
            made[channel_id] = self._next_id
            self.subscriptions[self._next_id] = channel_id
            self._next_id += 1
        self.send({'op': 'subscribe', 'subscriptions': [
            {'id': sub, 'channelId': channel} for channel, sub in made.items()]})
        return made

    def by_topic(self):
        """Messages received, grouped: topic -> list of (log time [ns], payload)."""
        grouped = {}
        for subscription, log_time, payload in self.messages:
            topic = self.channels[self.subscriptions[subscription]]['topic']
            grouped.setdefault(topic, []).append((log_time, payload))
        return grouped

    def close(self):
        """Close the connection (idempotent)."""
        try:
            self.ws.close()
        except (OSError, ConnectionClosed):
            pass
        self.closed = True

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
import socket
import struct
import time
from urllib.parse import urlparse

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

__all__ = ['FoxgloveClient', 'SUBPROTOCOL', 'MESSAGE_DATA', 'TIME']

SUBPROTOCOL = 'foxglove.sdk.v1'
MESSAGE_DATA = 0x01
TIME = 0x02


class FoxgloveClient:
    """One connection; frames are read only by :meth:`poll` (a test can stall it at will).

    One thread at a time polls a client. ``max_queue`` is the frames the connection's own
    reading thread holds before it stops reading the socket (None: no limit, the client never
    holds the server back); ``receive_buffer`` [bytes] the socket's receive buffer (a small
    one makes a stalled client felt by the server at once).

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

    def __init__(self, url, subprotocols=(SUBPROTOCOL,), timeout=10.0, max_queue=None,
                 receive_buffer=None):
        deadline = time.monotonic() + timeout
        host, port = urlparse(url).hostname, urlparse(url).port
        while True:
            try:
                sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                if receive_buffer:  # before connecting: the TCP window follows it
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
                sock.connect((host, port))
                self.ws = connect(url, sock=sock, subprotocols=list(subprotocols),
                                  max_size=None, max_queue=max_queue, open_timeout=timeout,
                                  legacy=True)
                break
            except ConnectionRefusedError:
                sock.close()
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


class StalledClient:
    """A client that completes the WebSocket handshake (RFC 6455), subscribes, then reads nothing.

    A plain socket with a small receive buffer: nothing reads it until :meth:`frames`, so the
    server feels it as a client that stopped reading (no library thread reads on its behalf).
    """

    def __init__(self, url, receive_buffer=4096):
        import base64
        import os
        parts = urlparse(url)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        self.sock.connect((parts.hostname, parts.port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f'GET / HTTP/1.1\r\nHost: {parts.hostname}:{parts.port}\r\n'
                           'Upgrade: websocket\r\nConnection: Upgrade\r\n'
                           f'Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n'
                           f'Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n').encode())
        self._buffer = b''
        while b'\r\n\r\n' not in self._buffer:
            self._buffer += self.sock.recv(4096)
        head, self._buffer = self._buffer.split(b'\r\n\r\n', 1)
        assert head.startswith(b'HTTP/1.1 101'), head

    def send(self, payload):
        """Send a JSON object as a masked text frame."""
        import os
        data = json.dumps(payload).encode()
        mask = os.urandom(4)
        header = bytes([0x81])
        if len(data) < 126:
            header += bytes([0x80 | len(data)])
        else:
            header += bytes([0x80 | 126]) + struct.pack('>H', len(data))
        self.sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def frames(self, quiet=1.0):
        """Read everything now; return the frames ``(opcode, payload)`` received so far."""
        self.sock.settimeout(quiet)
        data = self._buffer
        try:
            while True:
                chunk = self.sock.recv(1 << 20)
                if not chunk:
                    break
                data += chunk
        except (TimeoutError, OSError):
            pass
        frames, at = [], 0
        while at + 2 <= len(data):
            opcode, length = data[at] & 0x0F, data[at + 1] & 0x7F
            at += 2
            if length == 126:
                length, at = struct.unpack_from('>H', data, at)[0], at + 2
            elif length == 127:
                length, at = struct.unpack_from('>Q', data, at)[0], at + 8
            if at + length > len(data):
                break
            frames.append((opcode, data[at:at + length]))
            at += length
        return frames

    def close(self):
        self.sock.close()

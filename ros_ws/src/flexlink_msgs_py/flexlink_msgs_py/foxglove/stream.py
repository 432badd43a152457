"""The flexlink topics served over the Foxglove WebSocket protocol (no rclpy).

A :class:`FoxgloveStream` is one WebSocket server (``foxglove-sdk``) with one channel per
topic: message encoding ``cdr``, schema encoding ``ros2msg``, the schema named by the ROS type
(``sensor_msgs/msg/JointState``) with the definition text the bags' MCAP schemas carry
(:func:`~flexlink_msgs_py.bag.metadata.message_definition`). Messages are forwarded as the CDR
bytes they arrived in, untouched. Foxglove (and Lichtblick) decode them with the schema.

Never on the critical path
--------------------------
Whoever delivers messages (the ``foxglove_server`` node's subscriptions, or a bag being
played) only appends them to a bounded :class:`FrameQueue`; a thread of its own takes them
from there and hands them to the server. When the queue is full the oldest frame is dropped
and counted: a stalled forwarder never blocks a callback. The server keeps at most
``backlog`` messages per client and drops a client's oldest data message when a client does
not read, so a slow or stalled client costs neither the graph nor the other clients anything.

The wall
--------
One channel is not a ROS topic: ``<namespace>/viewer/wall`` (JSON, ``{"position": m,
"enabled": bool}``), the wall's position read off each ``beam_marker`` (its ``wall`` cube, whose
face is at the centre less half its thickness), so that a plot can draw the wall beside the
tip position. It is derived when the marker is forwarded; the marker itself goes out
untouched.

Time
----
Every message is logged at its simulated time: the stamp of its header (or of ``/clock``),
else the newest simulated time seen. The clock topic's stamps are also broadcast as the
server time (the protocol's ``time`` capability), so Foxglove's timeline runs on the
simulated clock, as nodes with ``use_sim_time`` do.

Protocol
--------
The server speaks the Foxglove WebSocket protocol (``serverInfo``, ``advertise``,
``subscribe``, binary ``messageData`` and ``time``, ``status`` for requests it refuses) under
the subprotocol name :data:`SUBPROTOCOL`; older clients that offer only
``foxglove.websocket.v1`` (the same protocol under its former name) are refused at the
handshake. It has no authentication: it binds to loopback unless told otherwise
(:func:`host_warning`).
"""

from collections import deque
from dataclasses import dataclass
import ipaddress
import logging
import threading
import time
from pathlib import Path
from types import ModuleType
from typing import Any, Callable, Iterable, Iterator, Optional

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag.metadata import fully_qualified, message_definition, stamp_ns
from flexlink_msgs_py.errors import InputError
from flexlink_msgs_py.foxglove.defaults import DEFAULT_HOST, DEFAULT_PORT

__all__ = ['ChannelSpec', 'FrameQueue', 'FoxgloveStream', 'SimulatedClock', 'contract_channels',
           'bag_channels', 'host_warning', 'check_port', 'paced', 'SUBPROTOCOL',
           'QUEUE_FRAMES', 'CLIENT_BACKLOG', 'LOGGER_NAME',
           'WALL_CHANNEL', 'wall_position', 'play_bag', 'stderr_sink']

#: WebSocket subprotocol of the server (foxglove-sdk; the protocol once named
#: ``foxglove.websocket.v1``).
SUBPROTOCOL = 'foxglove.sdk.v1'
#: Frames the queue between the message source and the server holds (about 1 s of a graph at
#: its fastest: 12 topics at 1 kHz).
QUEUE_FRAMES = 20_000
#: Messages the server buffers per client before dropping the client's oldest.
CLIENT_BACKLOG = 4096
#: The Python logger of the stream (the SDK's own lines go to ``foxglove`` loggers).
LOGGER_NAME = 'flexlink.foxglove'

#: Name of the derived wall channel, relative to the graph's namespace.
WALL_CHANNEL = 'viewer/wall'
#: Its JSON schema.
_WALL_SCHEMA = {'title': 'flexlink wall', 'type': 'object', 'properties': {
    'position': {'type': 'number', 'description': 'wall face position along the tip travel [m]'},
    'enabled': {'type': 'boolean', 'description': 'false when the run has no wall'}}}

#: First line of the definition of a type whose first field is a Header or a Time.
_STAMP_FIRST = ('std_msgs/Header ', 'builtin_interfaces/Time ')


@dataclass(frozen=True)
class ChannelSpec:
    """One channel: a topic as stored or resolved, with its ROS type.

    Attributes
    ----------
    topic : str
        Fully qualified topic name (``/joint_states``, ``/arm1/joint_states``).
    msgtype : str
        ROS type name, for example ``sensor_msgs/msg/JointState``; also the schema name.
    """

    topic: str
    msgtype: str

    @property
    def schema_text(self) -> str:
        """The ``ros2msg`` definition, the text of the bags' MCAP schema."""
        return message_definition(self.msgtype)

    @property
    def stamped(self) -> bool:
        """True when the message starts with a Header or a Time (its stamp is read)."""
        return self.schema_text.startswith(_STAMP_FIRST)

    @property
    def is_clock(self) -> bool:
        """True for the clock topic (``/clock``, ``/<ns>/clock``)."""
        return self.msgtype == contract.CLOCK.msgtype and \
            self.topic.rsplit('/', 1)[-1] == contract.CLOCK.name


def contract_channels(namespace: str = '/', topic_names: Optional[dict[str, str]] = None
                      ) -> list['ChannelSpec']:
    """The channels of ``contract.RECORDED_TOPICS`` in ``namespace``.

    Parameters
    ----------
    namespace : str
        Absolute namespace of the graph.
    topic_names : dict, optional
        Contract name -> resolved name (a node passes the names its subscriptions resolved
        to, remappings applied); missing ones are qualified in ``namespace``.

    Returns
    -------
    list of ChannelSpec
    """
    names = topic_names or {}
    return [ChannelSpec(names.get(t.name) or fully_qualified(t.name, namespace), t.msgtype)
            for t in contract.RECORDED_TOPICS]


def bag_channels(info: dict[str, Any]) -> list['ChannelSpec']:
    """The channels of a bag: one per stored topic (``bag_info(...)['topics']``)."""
    return [ChannelSpec(name if name.startswith('/') else '/' + name, topic['type'])
            for name, topic in info['topics'].items()]


def host_warning(host: str) -> str | None:
    """The warning to print for serving on ``host``, None for a loopback address.

    Raises
    ------
    InputError
        When ``host`` is empty.
    """
    if not isinstance(host, str) or not host.strip():
        raise InputError(f'host {host!r} refused: must be an address or a host name')
    if host == 'localhost':
        return None
    try:
        if ipaddress.ip_address(host).is_loopback:
            return None
    except ValueError:
        pass
    return (f'serving on {host}: any machine that reaches it can read every topic (the '
            'Foxglove WebSocket protocol has no authentication)')


def check_port(port: object) -> int:
    """``port`` as an int in [0, 65535] (0: any free port), else :class:`InputError`."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(f'port {port!r} refused: must be an integer in [0, 65535] (0 = any '
                         'free port)')
    return port


def wall_position(marker_cdr: bytes) -> tuple[float, bool] | None:
    """``(position [m], enabled)`` of the wall in a serialized ``beam_marker``, else None.

    The plant draws the wall as the marker of namespace ``wall``: a cube whose face is at
    ``pose.position.y - scale.y / 2``, transparent (alpha 0) when the wall is disabled.
    """
    from flexlink_msgs_py.bag.io import deserialize
    try:
        markers = deserialize(marker_cdr, contract.BEAM_MARKER.msgtype).markers
    except Exception:  # noqa: B902 - a message that does not decode has no wall to show
        return None
    for marker in markers:
        if marker.ns == 'wall':
            return (float(marker.pose.position.y - marker.scale.y / 2),
                    bool(marker.color.a > 0))
    return None


class FrameQueue:
    """A bounded, thread-safe queue that drops its oldest frame when full, and counts.

    Parameters
    ----------
    capacity : int
        Frames held at most (> 0).

    Attributes
    ----------
    received : int
        Frames put so far.
    dropped : int
        Frames dropped because the queue was full.
    """

    def __init__(self, capacity: int = QUEUE_FRAMES) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f'capacity {capacity!r} refused: must be an integer > 0')
        self._frames: deque[tuple[str, bytes]] = deque(maxlen=capacity)
        self._ready = threading.Condition(threading.Lock())
        self.received = 0
        self.dropped = 0
        self.closed = False

    def put(self, frame: tuple[str, bytes]) -> bool:
        """Append ``frame``; return False when the oldest frame was dropped for it."""
        with self._ready:
            full = len(self._frames) == self._frames.maxlen
            self._frames.append(frame)
            self.received += 1
            if full:
                self.dropped += 1
            self._ready.notify()
        return not full

    def take(self, timeout: float | None = None) -> list[tuple[str, bytes]]:
        """Every frame held (oldest first), waiting up to ``timeout`` [s] for one."""
        with self._ready:
            if not self._frames and not self.closed:
                self._ready.wait(timeout)
            frames = list(self._frames)
            self._frames.clear()
        return frames

    def close(self) -> None:
        """Wake a waiting :meth:`take` for good."""
        with self._ready:
            self.closed = True
            self._ready.notify_all()


class SimulatedClock:
    """The simulated time of a stream: the newest stamp seen [ns], never going back."""

    def __init__(self) -> None:
        self.now_ns = 0

    def stamp(self, spec: ChannelSpec, data: bytes) -> int:
        """The log time [ns] of one message: its own stamp, else the newest one seen."""
        stamp = stamp_ns(data) if spec.stamped else None
        if stamp is None or stamp < 0:
            return self.now_ns
        if stamp > self.now_ns:
            self.now_ns = stamp
        return stamp


class _Listener:
    """Server callbacks: subscriptions logged, counted."""

    def __init__(self, logger: logging.Logger) -> None:
        self.logger = logger
        self.subscriptions = 0

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.subscriptions += 1
        self.logger.debug(f'client {client.id} subscribed to {channel.topic}')

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self.logger.debug(f'client {client.id} unsubscribed from {channel.topic}')


class _SdkLines(logging.Handler):
    """The SDK's log records handed to the sink of the newest stream."""

    sink: Callable[[int, str], None] | None = None
    #: The server's own start and stop lines: the stream says where it serves itself.
    LIFECYCLE = ('Started server', 'Shutting down', 'Shutdown complete')

    def emit(self, record: logging.LogRecord) -> None:
        sink = self.sink
        text = record.getMessage()
        if sink is not None and not text.startswith(self.LIFECYCLE):
            sink(record.levelno, text)


_SDK_LINES = _SdkLines()


def _route_sdk_logging(sink: Callable[[int, str], None]) -> None:
    """The SDK's log lines (refused requests, handshakes) to ``sink(level, text)``.

    The SDK forwards its lines to the Python loggers ``foxglove.*`` once enabled (and adds a
    root handler, which is taken away again: nothing else of the process logs differently).
    """
    _SDK_LINES.sink = sink
    logger = logging.getLogger('foxglove')
    if _SDK_LINES not in logger.handlers:
        root = logging.getLogger()
        before = list(root.handlers)
        from foxglove import _foxglove_py
        _foxglove_py.enable_logging(logging.INFO)
        for handler in root.handlers[:]:
            if handler not in before:
                root.removeHandler(handler)
        logger.setLevel(logging.INFO)
        logger.propagate = False
        logger.addHandler(_SDK_LINES)


def stderr_sink(prefix: str) -> Callable[[int, str], None]:
    """A log sink printing ``<prefix>: <text>`` (warnings and errors say so) on stderr."""
    import sys

    def sink(level: int, text: str) -> None:
        kind = 'error: ' if level >= logging.ERROR else \
            'warning: ' if level >= logging.WARNING else ''
        print(f'{prefix}: {kind}{text}', file=sys.stderr, flush=True)
    return sink


class FoxgloveStream:
    """A Foxglove WebSocket server with one channel per topic, fed through a bounded queue.

    Parameters
    ----------
    channels : list of ChannelSpec
    host : str
        Address to bind (default loopback; see :func:`host_warning`).
    port : int
        TCP port; 0 takes any free one (:attr:`port` tells which).
    name : str
        Server name shown by the clients.
    queue_frames : int
        Capacity of the :class:`FrameQueue` between :meth:`publish` and the server.
    backlog : int
        Messages the server buffers per client (its oldest data message is dropped past it).
    log : callable, optional
        ``log(level, text)`` for the server's lines (a refused request, a client that went
        away): one line each; default on stderr.

    Attributes
    ----------
    queue : FrameQueue
    forwarded : int
        Messages handed to the server.
    """

    def __init__(self, channels: Iterable[ChannelSpec], host: str = DEFAULT_HOST,
                 port: int = DEFAULT_PORT, name: str = 'flexlink',
                 queue_frames: int = QUEUE_FRAMES, backlog: int = CLIENT_BACKLOG,
                 log: Callable[[int, str], None] | None = None) -> None:
        import foxglove
        from foxglove.websocket import Capability
        host_warning(host)
        check_port(port)
        self.logger = logging.getLogger(LOGGER_NAME)
        _route_sdk_logging(log or stderr_sink('flexlink'))
        self.queue = FrameQueue(queue_frames)
        self.clock = SimulatedClock()
        self.forwarded = 0
        self._listener = _Listener(self.logger)
        self._context = foxglove.Context()
        self._specs: dict[str, ChannelSpec] = {}
        self._channels: dict[str, Any] = {}
        self._walls: dict[str, Any] = {}
        for spec in channels:
            self._add_channel(foxglove, spec)
            if spec.msgtype == contract.BEAM_MARKER.msgtype:
                namespace = spec.topic.rsplit('/', 1)[0] or '/'
                self._walls[spec.topic] = foxglove.Channel(
                    fully_qualified(WALL_CHANNEL, namespace), schema=_WALL_SCHEMA,
                    context=self._context)
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, capabilities=[Capability.Time],
                server_listener=self._listener,  # type: ignore[arg-type]  # the two callbacks
                context=self._context,
                message_backlog_size=int(backlog))
        except RuntimeError as error:
            raise InputError(f'cannot serve on {host}:{port} ({error})') from None
        self.host = host
        self._thread = threading.Thread(target=self._forward, name='foxglove-forwarder',
                                        daemon=True)
        self._thread.start()

    def _add_channel(self, foxglove: ModuleType, spec: ChannelSpec) -> None:
        schema = foxglove.Schema(name=spec.msgtype, encoding='ros2msg',
                                 data=spec.schema_text.encode('utf8'))
        self._channels[spec.topic] = foxglove.Channel(
            spec.topic, schema=schema, message_encoding='cdr', context=self._context)
        self._specs[spec.topic] = spec

    @property
    def port(self) -> int:
        """The TCP port the server listens on."""
        return self.server.port

    @property
    def url(self) -> str:
        """``ws://host:port`` of the server."""
        host = f'[{self.host}]' if ':' in self.host else self.host
        return f'ws://{host}:{self.port}'

    @property
    def topics(self) -> list[str]:
        """The topics of the forwarded channels, in order (the wall channel not included)."""
        return list(self._channels)

    def publish(self, topic: str, data: bytes) -> None:
        """Queue one serialized message of ``topic`` for the clients (never blocks)."""
        self.queue.put((topic, data))

    def log_now(self, topic: str, data: bytes) -> int:
        """Hand one message to the server at once, in the caller's thread; return its time.

        For a source that paces itself (a bag being played): no queue in between.
        """
        spec = self._specs[topic]
        t_ns = self.clock.stamp(spec, data)
        self._channels[topic].log(data, log_time=t_ns)
        if spec.is_clock:
            self.server.broadcast_time(t_ns)
        elif topic in self._walls:
            wall = wall_position(data)
            if wall is not None:
                self._walls[topic].log({'position': wall[0], 'enabled': wall[1]},
                                       log_time=t_ns)
        self.forwarded += 1
        return t_ns

    def restart(self) -> None:
        """Tell the clients that time starts again (a bag played in a loop)."""
        self.clock = SimulatedClock()
        self.server.clear_session()

    def _forward(self) -> None:
        queue = self.queue
        while True:
            frames = queue.take(timeout=0.5)
            for topic, data in frames:
                if topic in self._specs:
                    self.log_now(topic, data)
            if queue.closed and not frames:
                return

    def stats(self) -> dict[str, int]:
        """Counts: ``received``, ``forwarded``, ``dropped`` (queue full), ``subscriptions``."""
        return {'received': self.queue.received, 'forwarded': self.forwarded,
                'dropped': self.queue.dropped, 'subscriptions': self._listener.subscriptions}

    def close(self, timeout: float = 2.0) -> None:
        """Forward what is queued (up to ``timeout`` [s]), stop the server (idempotent)."""
        if self.queue.closed:
            return
        self.queue.close()
        self._thread.join(timeout)
        self.server.stop()


def paced(messages: Iterable[tuple[ChannelSpec, bytes]], rate: float = 1.0,
          start_offset_s: float = 0.0, sleep: Callable[[float], object] = time.sleep,
          monotonic: Callable[[], float] = time.monotonic
          ) -> Iterator[tuple[ChannelSpec, bytes]]:
    """Yield ``messages`` at the pace of their simulated time divided by ``rate``.

    The simulated time of a message is the newest stamp seen so far (a header stamp, the
    clock's), so messages without a stamp keep the pace of those around them, and the pace
    never goes back. The player's semantics: ``rate`` 1.0 is real time, 2.0 twice as fast,
    0 as fast as possible; ``start_offset_s`` skips that much simulated time from the first
    stamp.

    Parameters
    ----------
    messages : iterable of (ChannelSpec, bytes)
    rate : float
        >= 0.
    start_offset_s : float
        [s] of simulated time, >= 0.

    Yields
    ------
    (ChannelSpec, bytes)
    """
    if not rate >= 0 or not start_offset_s >= 0:
        raise ValueError(f'rate {rate!r} and start_offset {start_offset_s!r} refused: must be '
                         '>= 0')
    clock = SimulatedClock()
    first: int | None = None
    wall0: float | None = None
    offset_ns = contract.seconds_to_ns(start_offset_s)
    for spec, data in messages:
        clock.stamp(spec, data)
        now = clock.now_ns
        if first is None:
            first = now
        if now - first < offset_ns:
            continue
        if wall0 is None:
            wall0, first = monotonic(), now
        elif rate > 0:
            delay = wall0 + (now - first) * 1e-9 / rate - monotonic()
            if delay > 0:
                sleep(delay)
        yield spec, data


def play_bag(stream: 'FoxgloveStream', path: str | Path, rate: float = 1.0, loop: bool = False,
             start_offset_s: float = 0.0) -> int:
    """Serve a bag on ``stream`` in simulated time; return the messages served.

    One pass after the other while ``loop`` (the clients are told that time starts again,
    :meth:`FoxgloveStream.restart`); see :func:`paced` for ``rate`` and ``start_offset_s``.
    Topics of the bag without a channel of ``stream`` are skipped.

    Parameters
    ----------
    stream : FoxgloveStream
        With the bag's channels (:func:`bag_channels`).
    path : str or Path
        Bag directory.
    """
    from flexlink_msgs_py.bag.io import iter_raw
    specs = dict(stream._specs)
    served = 0
    while True:
        messages = ((specs[name], data) for name, data in
                    ((topic if topic.startswith('/') else '/' + topic, data)
                     for topic, _, _, data in iter_raw(path)) if name in specs)
        before = served
        for spec, data in paced(messages, rate, start_offset_s):
            stream.log_now(spec.topic, data)
            served += 1
        if not loop or served == before:  # a pass with nothing to play ends a loop too
            return served
        stream.restart()

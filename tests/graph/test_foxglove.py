"""A running graph and its bag seen through the Foxglove WebSocket protocol.

One graph run (``flexlink run --processes``, 0.5 s of case (a); its recorder is a process of
its own, as the server is, so both discover the graph alike) is watched by a
``foxglove_server`` node and three protocol clients (support/foxglove_client.py): one that reads
everything, one that stalls (subscribes, then reads nothing until the run is over) and one that
disconnects in the middle of the stream. The run is compared with the batch engine bit for bit;
what the reading client received is compared with the bag byte for byte and decoded with
``rclpy.serialization``. Then the same bag is played by ``flexlink bag serve``."""

import os
from pathlib import Path
import re
import signal
import socket
import subprocess
import threading

from mcap.reader import make_reader
import pytest
from rclpy.serialization import deserialize_message

from flexlink_impedance_controller.nodes.graph import NodeProcesses
from flexlink_msgs_py import contract
from flexlink_msgs_py.bag.io import iter_raw, read_bag
from flexlink_msgs_py.bag.metadata import contract_topic, stamp_ns
from support.foxglove_client import FoxgloveClient, StalledClient
from support.rosgraph import executable, wait_for
from support.run_compare import assert_same_run, batch

REPO = Path(__file__).resolve().parents[2]
SCENARIO = 'case_a.yaml'
ARGUMENTS = ['--duration', '0.95']
#: The contract's recorded topics, and the derived wall channel.
CHANNELS = {f'/{t.name}' for t in contract.RECORDED_TOPICS} | {'/viewer/wall'}
#: Per-client buffer of the server (the default): more than the run's messages, so that the
#: reading client loses none however far it lags.
BACKLOG = 4096
#: Per-step messages of each topic the live server must have (it joins the running graph
#: late, by a load-dependent delay).
MIN_PER_STEP = 20
#: Plays of the bag at most before a client that reads nothing must have overflowed.
MAX_PLAYS = 40
#: Messages at the end of a topic the server may not get from a node that exits at once.
MAX_TAIL_LOST = 3
URL = re.compile(r'on (ws://\S+) ')
#: Wall time the run may take [s] (its default, 70 s for 0.5 s, was reached once with the
#: machine's two cores under a load of 16: four processes starting took 48 s).
RUN_TIMEOUT_S = 300


def _served_url(log, process):
    found = []

    def seen():
        found[:] = URL.findall(log.read_text(errors='replace')) if log.exists() else []
        return bool(found)
    wait_for(seen, f'the server line in {log}', timeout=30, process=process)
    return found[0]


def _connected(url, **options):
    client = FoxgloveClient(url, **options)
    client.until(lambda: client.server_info is not None and
                 {c['topic'] for c in client.channels.values()} >= CHANNELS, 20, 'advertise')
    return client


class _Reader(threading.Thread):
    """Reads a client's frames until told to stop (optionally leaving after ``leave_after``)."""

    def __init__(self, client, leave_after=None):
        super().__init__(daemon=True)
        self.client = client
        self.leave_after = leave_after
        self.stop = threading.Event()
        self.left = False

    def run(self):
        while not self.stop.is_set() and not self.client.closed:
            self.client.poll(0.05)
            if self.leave_after is not None and len(self.client.messages) >= self.leave_after:
                # gone without a close handshake, in the middle of the stream
                self.client.ws.socket.shutdown(socket.SHUT_RDWR)
                self.client.ws.socket.close()
                self.left = True
                return


@pytest.fixture(scope='module')
def live(tmp_path_factory):
    folder = tmp_path_factory.mktemp('foxglove')
    # the server's log unbuffered: the test reads it while the server runs
    nodes = NodeProcesses(env=dict(os.environ, RCUTILS_LOGGING_BUFFERED_STREAM='0'),
                          grace_s=10.0)
    log = folder / 'foxglove_server.log'
    clients = []
    try:
        server = nodes.start('foxglove_server', '-p', 'port:=0', '-p',
                             f'client_backlog:={BACKLOG}', log=log)
        url = _served_url(log, server)
        reader, leaver = _connected(url), _connected(url)
        clients += [reader, leaver]
        for client in clients:
            client.subscribe(list(client.channels))
        stalled = StalledClient(url)
        clients.append(stalled)
        stalled.send({'op': 'subscribe', 'subscriptions': [
            {'id': i + 1, 'channelId': c} for i, c in enumerate(reader.channels)]})
        threads = [_Reader(reader), _Reader(leaver, leave_after=200)]
        for thread in threads:
            thread.start()
        run = subprocess.run(
            [executable('flexlink'), 'run', str(REPO / 'scenarios' / SCENARIO), '--output',
             str(folder / 'run'), '--no-figures', '--domain-id', os.environ['ROS_DOMAIN_ID'],
             '--processes', '--timeout', str(RUN_TIMEOUT_S), *ARGUMENTS], cwd=REPO,
            capture_output=True, text=True, timeout=RUN_TIMEOUT_S + 60)
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
        bag = folder / 'run' / 'bag'
        expected = sum(1 for _ in iter_raw(bag))  # messages in the bag
        # The reading client has everything once the bag's last message of every topic came
        # through (its thread reads, this one only looks), or once nothing has come for
        # QUIET_S after the run ended: a node that publishes and exits at once may leave the
        # server (a late reader) without its last messages, which DDS does not redeliver once
        # the writer is gone; the recorder, matched from the start, has them.
        last_clock = [data for topic, _, _, data in iter_raw(bag) if topic == '/clock'][-1]
        wait_for(_has_the_last_messages_or_quiet(reader, bag), 'the last message of every '
                 'topic, or a quiet time', timeout=60, poll_s=0.1)
        threads[0].stop.set()
        for thread in threads:
            thread.join(5)
        yield {'folder': folder, 'bag': bag, 'url': url, 'log': log, 'server': server,
               'reader': reader, 'stalled': stalled, 'leaver': threads[1],
               'expected': expected, 'last_clock': last_clock}
    finally:
        for client in clients:
            client.close()
        nodes.stop()


#: [s] without a message after the run ended: the reading client got all it will.
QUIET_S = 3.0


def _has_the_last_messages_or_quiet(client, bag):
    """A condition: ``client`` received the bag's last message of every topic, or nothing
    for :data:`QUIET_S`."""
    import time
    last = {topic: data for topic, _, _, data in iter_raw(bag)}
    missing = set(last)
    seen = [0]
    newest = [time.monotonic()]

    def received_all():
        messages = client.messages[seen[0]:]  # the reader thread appends meanwhile
        seen[0] += len(messages)
        if messages:
            newest[0] = time.monotonic()
        for subscription, _, payload in messages:
            topic = client.channels[client.subscriptions[subscription]]['topic']
            if topic in missing and _unpadded(payload, [last[topic]]) == last[topic]:
                missing.discard(topic)
        return not missing or time.monotonic() - newest[0] > QUIET_S
    return received_all


def test_the_run_watched_is_the_batch_run_bit_for_bit(live, tmp_path):
    code, summary, err = batch(tmp_path, SCENARIO, ARGUMENTS)
    assert code == 0, err
    assert_same_run(live['folder'] / 'run', SCENARIO, ARGUMENTS, summary)


def test_channels_carry_the_bags_schemas(live):
    reader = live['reader']
    assert reader.ws.subprotocol == 'foxglove.sdk.v1'
    assert 'time' in reader.server_info['capabilities']
    (chunk,) = sorted(live['bag'].glob('*.mcap'))
    with open(chunk, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    schemas = {s.name: s for s in summary.schemas.values()}
    channels = {c['topic']: c for c in reader.channels.values()}
    for channel in summary.channels.values():
        advertised = channels[channel.topic]
        schema = summary.schemas[channel.schema_id]
        assert (advertised['encoding'], advertised['schemaName'],
                advertised['schemaEncoding']) == ('cdr', schema.name, 'ros2msg')
        assert advertised['schema'] == schema.data.decode(), channel.topic
    assert set(channels) == {c.topic for c in summary.channels.values()} | {'/viewer/wall'}
    assert len(schemas) == len({c['schemaName'] for c in channels.values()}) - 1


def test_every_message_is_the_bags_bytes_and_decodes_to_its_values(live):
    received = live['reader'].by_topic()
    stored = {}
    for topic, msgtype, _, data in iter_raw(live['bag']):
        stored.setdefault(topic, []).append(data)
    assert '/viewer/wall' in received and set(received) <= set(stored) | {'/viewer/wall'}
    # A topic with a few messages only (the scenario's events, the plant's faults) may have
    # had them all before the server joined; none after the latest per-step join.
    missing = set(stored) - set(received)
    assert not {topic for topic in missing if contract_topic(topic).per_step}, missing
    joined_ns = max(stamp_ns(received[topic][0][1])
                    for topic in stored if contract_topic(topic).per_step)
    for topic in missing:
        assert max(stamp_ns(data) for data in stored[topic]) < joined_ns, topic
    for topic, datas in stored.items():
        if topic not in received:
            continue
        # The graph does not wait for a viewer: the server joins late (it discovers the
        # new graph's publishers while the plant already steps; seen: 0.01 to 0.89 s of this
        # run, the latest on a loaded machine), and may see a marker the recorder was not yet
        # there for. From its first message of the bag on it has every one, the bag's bytes
        # untouched.
        payloads = [_unpadded(payload, datas) for _, payload in received[topic]]
        in_bag = [payload for payload in payloads if payload in datas]
        assert in_bag, (topic, len(payloads), len(datas))
        first = datas.index(in_bag[0])
        # every one from there on, in order; at most the last few missing (see the fixture)
        assert in_bag == datas[first:first + len(in_bag)], topic
        assert len(datas) - first - len(in_bag) <= MAX_TAIL_LOST, topic
        if contract_topic(topic).per_step:
            # (at least MIN_PER_STEP: enough steps to check their bytes and their order)
            assert payloads == in_bag and len(payloads) >= MIN_PER_STEP, topic
    bag = read_bag(live['bag'])
    readers = {contract.TIP_STATE: contract.read_tip_state,
               contract.CONTACT_WRENCH: contract.read_contact_wrench,
               contract.COMMAND: contract.read_command,
               contract.DESIRED_TIP: contract.read_desired_tip,
               contract.JOINT_STATES: contract.read_joint_states,
               contract.MODAL_STATES: contract.read_modal_states,
               contract.CONTROLLER_STATE: contract.read_controller_state}
    for topic, read in readers.items():  # (per-step topics: what it got is in the bag)
        live_values = [read(deserialize_message(payload, topic.python_class))
                       for _, payload in received[f'/{topic.name}']]
        bag_values = [read(msg) for _, msg in bag[topic.name]]
        assert _a_run_to_the_end(live_values, bag_values), topic.name
        # logged at the simulated time of the message
        assert [t for t, _ in received[f'/{topic.name}']] == [v[0] for v in live_values]
    clocks = [stamp_ns(data) for data in stored['/clock']]
    times = live['reader'].times  # the server time is the clock topic
    # from the server's late join on (as the per-step topics: a clean-clone run on a loaded
    # machine saw 546 of the run's 951 clocks), every clock to the end
    assert _a_run_to_the_end(times, clocks) and len(times) >= MIN_PER_STEP


def test_the_wall_channel_is_the_markers_wall(live):
    walls = live['reader'].by_topic()['/viewer/wall']
    assert len(walls) == len(live['reader'].by_topic()['/beam_marker']) > 20
    assert {payload for _, payload in walls} == {b'{"position": 0.16, "enabled": true}'}


def test_a_stalled_client_costs_the_graph_and_the_other_clients_nothing(live):
    # It subscribed to everything and read nothing while the graph ran: the run finished and
    # equals batch (above), the reading client got every message (above) and the last one.
    assert _near_the_last_clock(live['reader'], live['bag'])
    frames = live['stalled'].frames()  # what it is sent is what it missed reading
    assert any(opcode == 2 for opcode, _ in frames)


def test_a_client_that_does_not_read_is_dropped_from_not_waited_for(live):
    # The bag played as fast as the server takes it to a client that reads nothing, with a
    # small per-client buffer: playing never waits for it (every message is handed to the
    # server), the client loses messages (its oldest data, or, once its buffer of control
    # messages overflows too, its connection), and what it got is in the bag's order.
    # The kernel's socket buffers (up to a few MB each way) absorb a short bag before the
    # server's own buffer fills, so the bag is played again until the server says it is full.
    from flexlink_msgs_py.bag.metadata import bag_info
    from flexlink_msgs_py.foxglove.stream import bag_channels, FoxgloveStream, play_bag
    lines = []
    stream = FoxgloveStream(bag_channels(bag_info(live['bag'])), port=0, backlog=16,
                            log=lambda level, text: lines.append(text))
    try:
        stalled = StalledClient(stream.url)
        stalled.send({'op': 'subscribe', 'subscriptions': [
            {'id': i + 1, 'channelId': i + 1} for i in range(len(stream.topics))]})
        wait_for(lambda: stream.stats()['subscriptions'] == len(stream.topics),
                 'the subscriptions', timeout=10)
        served = []
        for _ in range(MAX_PLAYS):
            served.append(play_bag(stream, live['bag'], rate=0, loop=False))
            if any('full' in line for line in lines):
                break
        wait_for(lambda: any('full' in line for line in lines), 'the server saying it is full',
                 timeout=10)
        received = [payload[13:] for opcode, payload in stalled.frames() if opcode == 2
                    and payload[0] == 0x01]
        # (it may get no message data at all: disconnected once its control messages, the
        # clock's times among them, overflow before any data reached its socket)
        assert served == [live['expected']] * len(served) and len(received) < sum(served)
        # in the bag's order within each play (a play starts again from the bag's start)
        # (a payload the bag holds more than once may stand for any of its places: the
        # earliest place after the previous message's is taken; none left is a new play)
        import bisect
        places = {}
        for i, (_, _, _, data) in enumerate(iter_raw(live['bag'])):
            places.setdefault(data, []).append(i)
        restarts, previous = 0, -1
        for data in received:
            if data not in places:
                continue
            after = places[data][bisect.bisect_right(places[data], previous):]
            if not after:
                restarts += 1
                after = places[data]
            previous = after[0]
        assert restarts < len(served)
    finally:
        stream.close()


def test_a_client_leaving_mid_stream_is_one_line_and_the_others_go_on(live):
    assert live['leaver'].left
    assert live['leaver'].client.messages  # it did get some
    reader = live['reader']
    assert _near_the_last_clock(reader, live['bag'])  # the others go on
    lines = [line for line in live['log'].read_text(errors='replace').splitlines()
             if 'Unregistered client' in line]
    assert len(lines) == 1, lines  # the leaver's (the other clients are still there)


BAD_REQUESTS = [
    ('malformed JSON', '{"op": "subscribe", ', 'Invalid message'),
    ('unknown channel', {'op': 'subscribe', 'subscriptions': [{'id': 900, 'channelId': 9999}]},
     'nknown channel'),
    ('unknown operation', {'op': 'launch'}, 'Invalid message'),
]


@pytest.mark.parametrize('what, request_, text', BAD_REQUESTS, ids=[b[0] for b in BAD_REQUESTS])
def test_bad_requests_are_answered_as_the_protocol_says_with_one_log_line(
        live, what, request_, text):
    client = _connected(live['url'])
    try:
        before = live['log'].read_text(errors='replace').splitlines()
        client.send(request_)
        client.until(lambda: client.statuses, 10, 'a status answer')
        (status,) = client.statuses
        assert status['level'] == 2 and text in status['message']  # 2: error
        # the server goes on: the client is still served
        client.send({'op': 'subscribe', 'subscriptions': [
            {'id': 1, 'channelId': next(iter(client.channels))}]})
        client.drain(quiet=0.3, limit=2)
        assert not client.closed
    finally:
        client.close()
    wait_for(lambda: len(_new_lines(live['log'], before, text)) >= 1, 'the log line',
             timeout=10)
    assert len(_new_lines(live['log'], before, text)) == 1


def _a_run_to_the_end(received, stored):
    """``received`` is a run of consecutive items of ``stored`` from its first one on, short of
    the end of ``stored`` by at most :data:`MAX_TAIL_LOST` (see the fixture)."""
    if not received or received[0] not in stored:
        return False
    first = stored.index(received[0])
    return received == stored[first:first + len(received)] and \
        len(stored) - first - len(received) <= MAX_TAIL_LOST


def _near_the_last_clock(client, bag):
    """``client``'s last clock is one of the bag's last :data:`MAX_TAIL_LOST` + 1 clocks."""
    clocks = [data for topic, _, _, data in iter_raw(bag) if topic == '/clock']
    return client.by_topic()['/clock'][-1][1] in clocks[-(MAX_TAIL_LOST + 1):]


def _unpadded(payload, datas):
    """``payload`` as the bag holds it: a message that crossed processes can carry up to 3
    zero bytes more than the same message delivered in its own process (the transport pads
    the serialized payload to 4 bytes; the CDR encapsulation is the same and so is every
    field). The bag's recorder ran in the graph's process."""
    for data in datas:
        if len(payload) - 4 < len(data) < len(payload) and payload.startswith(data) and \
                not payload[len(data):].strip(b'\0'):
            return data
    return payload


def _new_lines(log, before, text):
    lines = log.read_text(errors='replace').splitlines()[len(before):]
    return [line for line in lines if text in line and 'foxglove_server' in line]


def test_bag_serve_plays_the_bag_in_simulated_time_with_its_bytes(live):
    process = subprocess.Popen(
        [executable('flexlink'), 'bag', 'serve', str(live['bag']), '--port', '0', '--rate',
         '0'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = process.stdout.readline()
        url = re.search(r'ws://\S+', line).group(0)
        client = _connected(url)
        client.subscribe(list(client.channels))
        assert process.wait(timeout=60) == 0
        client.drain(quiet=0.5)
        out = process.stdout.read()
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            process.wait(10)
    served = client.by_topic()
    stored = {}
    for topic, _, _, data in iter_raw(live['bag']):
        stored.setdefault(topic, []).append(data)
    for topic, datas in stored.items():
        assert [payload for _, payload in served[topic]] == datas, topic
        if contract_topic(topic).per_step:
            assert [t for t, _ in served[topic]] == [stamp_ns(d) for d in datas]
    assert client.times == [stamp_ns(d) for d in stored['/clock']]
    assert f'served {live["expected"]} messages' in out

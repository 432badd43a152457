"""The lockstep node graph's real-time factor, against its floor (issues 5 and 11).

Runs case (a) through ``flexlink run`` (1 ms plant step, 1 kHz control, plant, controller,
scenario and recorder) as four processes and with ``--single-process``, and measures the
real-time factor of the stepping phase from the bag itself: simulated time covered divided by
the wall time between the first and the last recorded ``/clock`` message (start-up and
analysis excluded). The floor is a bare two-process ping-pong of one small message each way
with the same rclpy and executor, measured in the same run: a lockstep loop across processes
cannot step faster than one round trip per step.

Targets (issue 11): four processes >= 1.0 real time and >= 0.4 of the floor; one process
>= 2.0 real time. With ``--repeat N`` every figure is measured N times, interleaved, and the
median is judged (the machine is shared: single runs are noisy). Prints the figures last;
exits 1 when a target is missed.
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'

PONG = r'''
import sys, rclpy, rclpy.executors
from rclpy.node import Node
from geometry_msgs.msg import AccelStamped
from flexlink_msgs_py.executors import make_executor
from flexlink_msgs_py.qos import qos_profile
rclpy.init()
node = Node('pong')
pub = node.create_publisher(AccelStamped, 'pong', qos_profile())
node.create_subscription(AccelStamped, 'ping', pub.publish, qos_profile())
executor = make_executor()
executor.add_node(node)
from rclpy.task import Future
never = Future()
try:
    while rclpy.ok():
        executor.spin_until_future_complete(never, timeout_sec=0.1)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass  # terminated by the measuring process
'''


def ping_pong(round_trips):
    """Round trips per second between this process and a bare echo process."""
    import rclpy
    from geometry_msgs.msg import AccelStamped
    from rclpy.node import Node

    from flexlink_msgs_py.executors import make_executor
    from flexlink_msgs_py.qos import qos_profile
    echo = subprocess.Popen([sys.executable, '-c', PONG])
    rclpy.init()
    node = Node('ping')
    from rclpy.task import Future
    state = {'count': 0}
    publisher = node.create_publisher(AccelStamped, 'ping', qos_profile())
    done = Future()
    message = AccelStamped()

    def on_pong(msg):
        state['count'] += 1
        if state['count'] < round_trips:
            publisher.publish(message)
        else:
            done.set_result(True)

    node.create_subscription(AccelStamped, 'pong', on_pong, qos_profile())
    executor = make_executor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30
        while node.count_subscribers('ping') == 0 or node.count_publishers('pong') == 0:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('echo process not discovered')
        time.sleep(0.5)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.01)
        start = time.perf_counter()
        publisher.publish(message)
        # The nodes' own dispatch: the executor's loop (flexlink_msgs_py.executors).
        while not done.done():
            executor.spin_until_future_complete(done, timeout_sec=1.0)
        elapsed = time.perf_counter() - start
    finally:
        echo.terminate()
        echo.wait()
        node.destroy_node()
        rclpy.try_shutdown()
    return round_trips / elapsed


def graph_factor(single, duration, folder, sets=()):
    """Real-time factor of one ``flexlink run`` of case (a), from the bag's log times."""
    from flexlink_msgs_py import bag
    from flexlink_msgs_py import contract
    command = [str(Path(sys.executable).parent / 'flexlink'), 'run', str(CASE_A),
               '--duration', str(duration), '--output', str(folder), '--no-analyze']
    for text in sets:
        command += ['--set', text]
    command.append('--single-process' if single else '--processes')
    started = time.perf_counter()
    result = subprocess.run(command, capture_output=True, text=True)
    total = time.perf_counter() - started
    if result.returncode != 0:
        raise RuntimeError(f'flexlink run failed: {result.stdout}{result.stderr}')
    clock = bag.read_bag(folder / 'bag')[contract.CLOCK.name]
    log_times = sorted(t for t, _ in clock)
    stamps = [contract.stamp_to_ns(m.clock) for _, m in clock]
    simulated = (max(stamps) - min(stamps)) * 1e-9
    wall = (log_times[-1] - log_times[0]) * 1e-9
    return simulated / wall, total


TARGETS = {'four processes': 1.0, 'one process': 2.0, 'four processes / floor': 0.4}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=5.0, help='simulated seconds')
    parser.add_argument('--round-trips', type=int, default=5000)
    parser.add_argument('--repeat', type=int, default=1, help='measurements of each figure')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    multi, single, floors, ratios, delayed = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            m, m_total = graph_factor(False, args.duration, Path(tmp) / f'multi{i}')
            # Reported, not judged: the same with the command one period late (pipelined).
            d, _ = graph_factor(False, args.duration, Path(tmp) / f'delayed{i}',
                                ['control.delay_steps=1'])
            delayed.append(d)
            s_, s_total = graph_factor(True, args.duration, Path(tmp) / f'single{i}')
            floor = ping_pong(args.round_trips) / 1000.0
            multi.append(m)
            single.append(s_)
            floors.append(floor)
            ratios.append(m / floor)
            print(f'run {i + 1}: four processes {m:.2f} ({m_total:.1f} s wall in all; '
                  f'{d:.2f} with control.delay_steps = 1), one process {s_:.2f} '
                  f'({s_total:.1f} s), floor {floor:.2f}, four / floor {m / floor:.2f}',
                  flush=True)
    # One lockstep step needs at least one cross-process round trip (state out, command
    # back), so the floor's real-time factor at a 1 ms step is round trips per second / 1000.
    figures = {'four processes': float(np.median(multi)), 'one process': float(np.median(single)),
               'four processes / floor': float(np.median(ratios))}
    print(f'ping-pong floor: real-time factor {np.median(floors):.2f} (median of '
          f'{args.repeat}) for a loop of one round trip per 1 ms step')
    print(f'four processes with control.delay_steps = 1 (reported): {np.median(delayed):.2f}')
    missed = []
    for name, value in figures.items():
        target = TARGETS[name]
        verdict = 'met' if value >= target else 'MISSED'
        if value < target:
            missed.append(name)
        print(f'{name + ":":<24} {value:.2f} (target >= {target:g}, median of {args.repeat}): '
              f'{verdict}')
    if missed:
        print('TARGET MISSED: ' + ', '.join(missed))
        return 1
    print('targets met')
    return 0


if __name__ == '__main__':
    sys.exit(main())

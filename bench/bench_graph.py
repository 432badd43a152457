"""Target 1 of issue 5: real-time factor of the lockstep node graph, against its floor.

Runs case (a) through ``flexlink run`` (1 ms plant step, 1 kHz control, plant, controller,
scenario and recorder) as four processes and with ``--single-process``, and measures the
real-time factor of the stepping phase from the bag itself: simulated time covered divided by
the wall time between the first and the last recorded ``/clock`` message (start-up and
analysis excluded). The floor is a bare two-process ping-pong of one small message each way
with the same rclpy and executor: a lockstep loop across processes cannot step faster than
one round trip per step.

Prints the figures last; exits 1 when a real-time factor is below 1.0.
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'

PONG = r'''
import sys, rclpy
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
while rclpy.ok():
    executor.spin_once(timeout_sec=0.1)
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
    state = {'count': 0}
    publisher = node.create_publisher(AccelStamped, 'ping', qos_profile())

    def on_pong(msg):
        state['count'] += 1
        if state['count'] < round_trips:
            publisher.publish(AccelStamped())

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
        publisher.publish(AccelStamped())
        while state['count'] < round_trips:
            executor.spin_once(timeout_sec=1.0)
        elapsed = time.perf_counter() - start
    finally:
        echo.terminate()
        echo.wait()
        node.destroy_node()
        rclpy.try_shutdown()
    return round_trips / elapsed


def graph_factor(single, duration, folder):
    """Real-time factor of one ``flexlink run`` of case (a), from the bag's log times."""
    from flexlink_msgs_py import bag
    from flexlink_msgs_py import contract
    command = [str(Path(sys.executable).parent / 'flexlink'), 'run', str(CASE_A),
               '--duration', str(duration), '--output', str(folder), '--no-analyze']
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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=5.0, help='simulated seconds')
    parser.add_argument('--round-trips', type=int, default=5000)
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    with tempfile.TemporaryDirectory() as tmp:
        multi, multi_total = graph_factor(False, args.duration, Path(tmp) / 'multi')
        single, single_total = graph_factor(True, args.duration, Path(tmp) / 'single')
    floor = ping_pong(args.round_trips)
    # One lockstep step needs at least one cross-process round trip (state out, command
    # back), so the floor's real-time factor at a 1 ms step is round trips per second / 1000.
    floor_factor = floor / 1000.0
    print(f'four processes:  real-time factor {multi:.2f} ({multi_total:.1f} s wall in all, '
          f'start-up included)')
    print(f'single process:  real-time factor {single:.2f} ({single_total:.1f} s wall in '
          'all)')
    print(f'ping-pong floor: {floor:.0f} round trips/s = real-time factor {floor_factor:.2f} '
          'for a loop of one round trip per 1 ms step')
    print(f'graph / floor:   four processes {multi / floor_factor:.2f}, single process '
          f'{single / floor_factor:.2f}')
    print(f'faster mode:     {"single process" if single > multi else "four processes"}')
    missed = [name for name, value in (('four processes', multi), ('single process', single))
              if value < 1.0]
    if missed:
        print('TARGET MISSED (real-time factor >= 1.0): ' + ', '.join(missed))
        return 1
    print('target met: real-time factor >= 1.0 in both modes')
    return 0


if __name__ == '__main__':
    sys.exit(main())

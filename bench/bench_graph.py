"""The lockstep node graph as ROS runs it, against the ping-pong floor of the same run.

Issue 20's targets, measured in one run:

* **CPU per lockstep step**, four processes (``flexlink run --processes``, each node what
  ``ros2 run`` starts), from ``/proc``: the CPU time each node process spent between the first
  and the last recorded ``/clock`` message (start-up and shutdown excluded) over the steps in
  between, summed: <= 1.2 ms. Wake-ups per step (voluntary context switches of all of a
  process's threads) are reported beside it.
* **Real-time factor**, case (a), 10 s, with the bag recorder: four processes >= 1.0, the
  same with ``control.delay_steps = 1`` >= 1.5, one process (``--single-process``) >= 2.0;
  simulated time over the wall time between the first and the last recorded ``/clock``.
* **The floor**: a two-process ping-pong with the project's executor, a ``modal_states``
  message (4 modes) out and a ``command`` back, N times in lockstep: with message objects
  (``contract.build_*``/``read_*``) and with the wire codec's bytes (``codec``), side by side.
  It gives round trips per second (a lockstep loop across processes cannot step faster than
  one round trip per step) and the CPU of a round trip on each side; the graph's figures are
  printed against it.

The machine is shared: ``/proc/loadavg`` is printed with every figure. With ``--repeat N``
every figure is measured N times, interleaved, and the median is judged. ``--json PATH``
writes the figures for ``run_all.py``'s table. Prints the figures last; exits 1 when a target
is missed.
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

from proccpu import load_average, ROLES, run_sampled

REPO = Path(__file__).resolve().parents[1]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'

#: Issue 20's targets.
TARGET_CPU_MS = 1.2
TARGET_FOUR = 1.0
TARGET_FOUR_DELAYED = 1.5
TARGET_ONE = 2.0

#: The echo side of the ping-pong: answers every ``modal_states`` with a ``command``.
ECHO = r'''
import sys, rclpy, rclpy.executors
from rclpy.node import Node
from rclpy.task import Future
from flexlink_msgs_py import codec, contract
from flexlink_msgs_py.ros.executors import make_executor
from flexlink_msgs_py.ros.qos import qos_profile
raw = sys.argv[1] == 'codec'
rclpy.init()
node = Node('pong')
pub = node.create_publisher(contract.COMMAND.python_class, 'command', qos_profile())
if raw:
    codec.prepare(4)
    def answer(data):
        t_ns, q, q_dot = codec.read_modal_states(data)
        pub.publish(codec.write_command(t_ns, q[0] + q_dot[3]))
else:
    def answer(msg):
        t_ns, q, q_dot = contract.read_modal_states(msg)
        pub.publish(contract.build_command(t_ns, q[0] + q_dot[3]))
node.create_subscription(contract.MODAL_STATES.python_class, 'modal_states', answer,
                         qos_profile(), raw=raw)
executor = make_executor()
executor.add_node(node)
never = Future()
try:
    while rclpy.ok():
        executor.spin_until_future_complete(never, timeout_sec=0.1)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass  # terminated by the measuring process
'''


def _process_cpu_s(pid):
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def ping_pong(round_trips, mode):
    """The floor: round trips per second, and CPU per round trip of each side [us].

    ``mode`` is ``objects`` or ``codec``; both sides spin the project's executor.
    """
    import rclpy
    from rclpy.node import Node
    from rclpy.task import Future

    from flexlink_msgs_py import contract
    from flexlink_msgs_py.ros import codec
    from flexlink_msgs_py.ros.executors import make_executor
    from flexlink_msgs_py.ros.qos import qos_profile
    raw = mode == 'codec'
    echo = subprocess.Popen([sys.executable, '-c', ECHO, mode])
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('ping', context=context)
    publisher = node.create_publisher(contract.MODAL_STATES.python_class, 'modal_states',
                                      qos_profile())
    done = Future()
    state = {'k': 0}
    q, q_dot = [0.1, 0.2, 0.3, 0.4], [1.0, 2.0, 3.0, 4.0]
    if raw:
        codec.prepare(4)

    def send():
        t_ns = state['k'] * 1_000_000
        publisher.publish(codec.write_modal_states(t_ns, q, q_dot) if raw else
                          contract.build_modal_states(t_ns, q, q_dot))

    def on_command(msg):
        t_ns, _ = codec.read_command(msg) if raw else contract.read_command(msg)
        if t_ns != state['k'] * 1_000_000:
            return
        state['k'] += 1
        if state['k'] < round_trips:
            send()
        else:
            done.set_result(True)

    node.create_subscription(contract.COMMAND.python_class, 'command', on_command,
                             qos_profile(), raw=raw)
    executor = make_executor(context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 60
        while node.count_subscribers('modal_states') == 0 or \
                node.count_publishers('command') == 0:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('echo process not discovered')
        time.sleep(1.0)  # every endpoint matched
        for _ in range(20):
            executor.spin_once(timeout_sec=0.01)
        echo_cpu = _process_cpu_s(echo.pid)
        own_cpu = time.process_time()
        start = time.perf_counter()
        send()
        while not done.done():
            executor.spin_until_future_complete(done, timeout_sec=1.0)
        elapsed = time.perf_counter() - start
        own_cpu = time.process_time() - own_cpu
        echo_cpu = _process_cpu_s(echo.pid) - echo_cpu
    finally:
        echo.terminate()
        echo.wait()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return {'round_trips_per_s': round_trips / elapsed,
            'cpu_ping_us': 1e6 * own_cpu / round_trips,
            'cpu_echo_us': 1e6 * echo_cpu / round_trips}


def graph_run(single, duration, folder, sets=()):
    """One ``flexlink run`` of case (a): real-time factor, CPU and wake-ups per step.

    Returns
    -------
    dict
        ``factor``, ``wall_s`` (the whole command), ``cpu_ms`` and ``wakeups`` (per step, by
        role and ``total``; four processes only).
    """
    from flexlink_msgs_py import contract
    from flexlink_msgs_py.bag import io as bag
    command = [str(Path(sys.executable).parent / 'flexlink'), 'run', str(CASE_A),
               '--duration', str(duration), '--output', str(folder), '--no-analyze']
    for text in sets:
        command += ['--set', text]
    command.append('--single-process' if single else '--processes')
    started = time.perf_counter()
    result, series = run_sampled(command)
    total = time.perf_counter() - started
    if result.returncode != 0:
        raise RuntimeError(f'flexlink run failed: {result.stdout}')
    clock = bag.read_bag(folder / 'bag')[contract.CLOCK.name]
    log_times = sorted(t for t, _ in clock)
    stamps = [contract.stamp_to_ns(m.clock) for _, m in clock]
    steps = max(len(set(stamps)) - 1, 1)
    simulated = (max(stamps) - min(stamps)) * 1e-9
    t0, t1 = log_times[0] * 1e-9, log_times[-1] * 1e-9
    figures = {'factor': simulated / (t1 - t0), 'wall_s': total,
               'others_cores': series.others_cores(t0, t1)}
    if not single:
        figures['cpu_ms'] = {k: 1e3 * v / steps for k, v in series.between(t0, t1).items()}
        figures['wakeups'] = {k: v / steps
                              for k, v in series.between(t0, t1, wakeups=True).items()}
    return figures


def _per_role(values, unit=''):
    return ', '.join(f'{role} {values[role]:.3f}{unit}' for role in ROLES)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=10.0, help='simulated seconds')
    parser.add_argument('--round-trips', type=int, default=4000)
    parser.add_argument('--repeat', type=int, default=1, help='measurements of each figure')
    parser.add_argument('--json', type=Path, default=None, help='write the figures here')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    runs = {'floor objects': [], 'floor codec': [], 'four': [], 'four delayed': [], 'one': []}
    loads = {name: [] for name in runs}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            for name in runs:
                loads[name].append(load_average())
                folder = Path(tmp) / f'{name.replace(" ", "_")}{i}'
                if name.startswith('floor'):
                    figures = ping_pong(args.round_trips, name.split()[1])
                    print(f'{name}: {figures["round_trips_per_s"]:.0f} round trips/s, CPU per '
                          f'round trip {figures["cpu_ping_us"]:.0f} us (state side) + '
                          f'{figures["cpu_echo_us"]:.0f} us (command side); load '
                          f'{loads[name][-1]}', flush=True)
                else:
                    sets = ['control.delay_steps=1'] if name == 'four delayed' else []
                    figures = graph_run(name == 'one', args.duration, folder, sets)
                    line = (f'{name}: real-time factor {figures["factor"]:.2f} '
                            f'({figures["wall_s"]:.1f} s wall in all)')
                    if 'cpu_ms' in figures:
                        line += (f'; CPU per step {figures["cpu_ms"]["total"]:.3f} ms '
                                 f'({_per_role(figures["cpu_ms"])}); wake-ups per step '
                                 f'{figures["wakeups"]["total"]:.1f} '
                                 f'({_per_role(figures["wakeups"])})')
                    print(line + f'; load {loads[name][-1]}, other processes '
                          f'{figures["others_cores"]:.2f} cores', flush=True)
                runs[name].append(figures)

    def median(name, *keys):
        values = []
        for figures in runs[name]:
            for key in keys:
                figures = figures[key]
            values.append(figures)
        return float(np.median(values))

    floor = {mode: {key: median(f'floor {mode}', key) for key in runs[f'floor {mode}'][0]}
             for mode in ('objects', 'codec')}
    floor_rt = floor['codec']['round_trips_per_s'] / 1000.0  # round trips per 1 ms step
    floor_cpu = (floor['codec']['cpu_ping_us'] + floor['codec']['cpu_echo_us']) * 1e-3
    results = {
        'load_average': loads,
        'floor': floor,
        'cpu_per_step_ms': {role: median('four', 'cpu_ms', role)
                            for role in list(ROLES) + ['total']},
        'cpu_per_step_delayed_ms': {role: median('four delayed', 'cpu_ms', role)
                                    for role in list(ROLES) + ['total']},
        'wakeups_per_step': {role: median('four', 'wakeups', role)
                             for role in list(ROLES) + ['total']},
        'others_cores': {name: [f['others_cores'] for f in runs[name]]
                         for name in ('four', 'four delayed', 'one')},
        'four': median('four', 'factor'), 'four_delayed': median('four delayed', 'factor'),
        'one': median('one', 'factor'), 'repeat': args.repeat, 'duration_s': args.duration,
    }
    judged = [
        ('CPU per lockstep step, four processes [ms]', results['cpu_per_step_ms']['total'],
         TARGET_CPU_MS, False),
        ('four processes, real-time factor', results['four'], TARGET_FOUR, True),
        ('four processes, control.delay_steps = 1', results['four_delayed'],
         TARGET_FOUR_DELAYED, True),
        ('one process, real-time factor', results['one'], TARGET_ONE, True)]
    results['targets'] = [{'figure': name, 'value': value, 'target': target,
                           'at_least': at_least,
                           'met': value >= target if at_least else value <= target}
                          for name, value, target, at_least in judged]
    print(f'ping-pong floor (codec): {floor_rt:.2f} round trips per ms, '
          f'{floor_cpu:.3f} ms of CPU per round trip (both sides); with message objects '
          f'{floor["objects"]["round_trips_per_s"] / 1000:.2f} per ms, '
          f'{(floor["objects"]["cpu_ping_us"] + floor["objects"]["cpu_echo_us"]) * 1e-3:.3f} '
          'ms')
    print(f'CPU per step, four processes: {_per_role(results["cpu_per_step_ms"], " ms")}; '
          f'{results["cpu_per_step_ms"]["total"] / floor_cpu:.1f} round trips of the floor; '
          f'with control.delay_steps = 1: {results["cpu_per_step_delayed_ms"]["total"]:.3f} ms')
    print(f'against the floor: four processes {results["four"] / floor_rt:.2f}, one process '
          f'{results["one"] / floor_rt:.2f} of its round trips per ms')
    missed = []
    for target in results['targets']:
        verdict = 'met' if target['met'] else 'MISSED'
        if not target['met']:
            missed.append(target['figure'])
        sign = '>=' if target['at_least'] else '<='
        print(f'{target["figure"] + ":":<46} {target["value"]:.3f} (target {sign} '
              f'{target["target"]:g}, median of {args.repeat}): {verdict}')
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))
    if missed:
        print('TARGET MISSED: ' + ', '.join(missed))
        return 1
    print('targets met')
    return 0


if __name__ == '__main__':
    sys.exit(main())

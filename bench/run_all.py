"""Run every benchmark of bench/; exit non-zero when any target is missed (``make bench``).

At the end it prints issue 20's table of the node graph's targets, from the figures
``bench_graph.py`` and ``bench_realtime.py`` measured in this run, against the ping-pong floor
measured in the same run, with the load average at each measurement.
"""

import json
from pathlib import Path
import subprocess
import sys
import tempfile

SCRIPTS = ('bench_batch.py', 'bench_fast.py', 'bench_sweep.py', 'bench_graph.py',
           'bench_realtime.py')
#: Scripts whose figures go into the table (they take ``--json PATH``).
TABLED = ('bench_graph.py', 'bench_realtime.py')


def _row(figure, target, measured, met, load):
    return f'| {figure} | {target} | {measured} | {met} | {load} |'


def graph_table(graph, realtime):
    """Markdown rows of issue 20's targets (either dict may be None: its script failed)."""
    rows = ['| figure | target | measured | met | load average |', '|---|---|---|---|---|']
    if graph is not None:
        floor, load = graph['floor'], graph['load_average']
        codec, objects = floor['codec'], floor['objects']
        floor_rt = codec['round_trips_per_s'] / 1000.0
        floor_cpu = (codec['cpu_ping_us'] + codec['cpu_echo_us']) * 1e-3
        rows.append(_row(
            'floor: two-process ping-pong, modal_states out, command back (codec bytes; '
            'message objects)', '-',
            f'{codec["round_trips_per_s"]:,.0f} round trips/s, {floor_cpu:.3f} ms CPU per '
            f'round trip; objects {objects["round_trips_per_s"]:,.0f}/s, '
            f'{(objects["cpu_ping_us"] + objects["cpu_echo_us"]) * 1e-3:.3f} ms', '-',
            load['floor codec'][0]))
        # bench_graph.py's targets, in its order: CPU, four, four delayed, one process.
        cpu_target, *factor_targets = graph['targets']
        cpu = graph['cpu_per_step_ms']
        rows.append(_row(
            'CPU per lockstep step, four processes, from /proc (sum)', '<= 1.2 ms',
            f'{cpu["total"]:.3f} ms (plant {cpu["plant"]:.3f}, controller '
            f'{cpu["controller"]:.3f}, scenario {cpu["scenario"]:.3f}, recorder '
            f'{cpu["recorder"]:.3f}); {cpu["total"] / floor_cpu:.1f} floor round trips; '
            f'{graph["wakeups_per_step"]["total"]:.1f} wake-ups per step',
            'yes' if cpu_target['met'] else '**no**',
            f'{load["four"][0]}; others {graph["others_cores"]["four"][0]:.2f} cores'))
        for (key, name), target in zip((('four', 'lockstep, four processes, case (a), recorder'),
                                        ('four delayed', 'same, control.delay_steps = 1'),
                                        ('one', 'lockstep, one process')), factor_targets):
            value = graph[key.replace(' ', '_')]
            rows.append(_row(f'{name}, {graph["duration_s"]:g} s', f'>= {target["target"]:g}',
                             f'{value:.2f} ({value / floor_rt:.2f} of the floor)',
                             'yes' if target['met'] else '**no**',
                             f'{load[key][0]}; others {graph["others_cores"][key][0]:.2f} '
                             'cores'))
    if realtime is not None:
        for case in realtime['cases']:
            if case['mode'] == 'four processes' and case['delay'] == 0:
                target = 'reported'
            elif case['mode'] == 'four processes':
                target = 'stable, < 1 % late, timer median within 2 %, p99 < 2 ms'
            else:
                target = ('timer median within 2 %, p99 < 2 ms' +
                          (', < 1 % late' if case['delay'] else ''))
            measured = (f'{case["late_percent"]:.2f} % late, p50 {case["p50_s"] * 1e3:.3f} '
                        f'ms, p99 {case["p99_s"] * 1e3:.3f} ms, factor {case["factor"]:.3f}'
                        + (', ended early' if case['failed'] else ''))
            if case['said_so']:
                measured += '; the plant said so at start'
            met = '-' if target == 'reported' else ('yes' if not case['missed'] else '**no**')
            beside = ', a second graph beside it' if case['beside'] else ''
            rows.append(_row(f'realtime, {case["mode"]}, control.delay_steps = '
                             f'{case["delay"]}{beside}, {realtime["duration_s"]:g} s', target,
                             measured, met,
                             f'{case["load_average"]}; others '
                             f'{case["others_cores"]:.2f} cores'))
    return '\n'.join(rows)


def main():
    here = Path(__file__).resolve().parent
    failed = []
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCRIPTS:
            print(f'== {name}', flush=True)
            command = [sys.executable, str(here / name)]
            if name in TABLED:
                command += ['--json', str(Path(tmp) / f'{name}.json')]
            result = subprocess.run(command)
            if result.returncode != 0:
                failed.append(name)
            path = Path(tmp) / f'{name}.json'
            figures[name] = json.loads(path.read_text()) if path.is_file() else None
    print('== summary')
    for name in SCRIPTS:
        print(f'{name:<20} {"MISSED" if name in failed else "met"}')
    print('\nthe node graph (issue 20), measured in this run:\n')
    print(graph_table(figures['bench_graph.py'], figures['bench_realtime.py']))
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())

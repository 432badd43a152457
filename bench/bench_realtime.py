"""The ``realtime`` clock at 1 kHz over a 10 s run of case (a) (issue 20's targets).

Runs ``flexlink run`` with ``plant.clock = realtime`` (the plant steps on a 1 ms wall-clock
timer with the latest command held) in four processes and in one, with
``control.delay_steps`` 0 and 1, and reads the plant's own report from the bag
(``plant_faults``, status ``realtime_stats``; from its log when the bag missed it): the
wall-clock period between timer callbacks (p50, p99, max), the real-time factor of its ticks
and the steps whose command came late (``realtime.fallback`` applied). The plant's verdict on
its timer at start (``realtime holds plant.step`` / ``cannot hold``, measured over its first
ticks) is read from its log.

Targets (issue 20): four processes with ``control.delay_steps = 1``: the run completes (stable),
< 1 % late commands, the timer's median period within 2 % of 1 ms and its p99 under two
periods; one process, with a second graph running beside it (a lockstep run of case (a) in a
process of its own, started before and stopped after): the same timer targets with both
delays and < 1 % late with the delay. A target the plant could not hold and said so at
start is printed as such (still a miss). ``/proc/loadavg`` is printed with every figure.
``--json PATH`` writes the figures for ``run_all.py``. Exits 1 when a target is missed.
"""

import argparse
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time


from proccpu import load_average, run_sampled

REPO = Path(__file__).resolve().parents[1]
CASE_A = REPO / 'scenarios' / 'case_a.yaml'
FLEXLINK = str(Path(sys.executable).parent / 'flexlink')

#: The plant's closing report in its log (the same figures as its ``realtime_stats`` event).
_REPORT = re.compile(r'(\d+) realtime steps, (\d+) with a late command; step period p50 '
                     r'([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms(?:; real-time factor '
                     r'([\d.]+))?')
#: The plant's verdict on its timer at start.
_VERDICT = re.compile(r'realtime (holds plant\.step|cannot hold plant\.step|holds plant\.step '
                      r'on the median but not in the tail)[^\n]*')

#: Late commands [%], timer median tolerance [fraction] and tail [periods] of issue 20.
LATE_LIMIT = 1.0
MEDIAN_TOLERANCE = 0.02
TAIL_PERIODS = 2.0
STEP_S = 1e-3


def _report_from_log(text):
    found = _REPORT.findall(text)
    if not found:
        return None
    steps, late, p50, p99, top, factor = found[-1]
    return {'steps': int(steps), 'late_steps': int(late), 'period_p50_s': float(p50) * 1e-3,
            'period_p99_s': float(p99) * 1e-3, 'period_max_s': float(top) * 1e-3,
            'realtime_factor': float(factor) if factor else float('nan')}


class SecondGraph:
    """A lockstep run of case (a) in a process of its own, beside the measured one."""

    def __init__(self, folder):
        self.process = subprocess.Popen(
            [FLEXLINK, 'run', str(CASE_A), '--duration', '1000', '--output', str(folder),
             '--no-analyze', '--single-process'], stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        time.sleep(8.0)  # started and stepping

    def stop(self):
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def measure(duration, single_process, delay_steps, beside=False):
    """One realtime run; a dict of figures (``failed`` says why the run ended early)."""
    from flexlink_msgs_py import contract
    from flexlink_msgs_py.bag import io as bag
    load = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        second = SecondGraph(Path(tmp) / 'beside') if beside else None
        try:
            load = load_average()
            folder = Path(tmp) / 'realtime'
            command = [FLEXLINK, 'run', str(CASE_A), '--duration', str(duration),
                       '--set', 'plant.clock=realtime',
                       '--set', f'control.delay_steps={delay_steps}', '--output', str(folder),
                       '--no-analyze', '--single-process' if single_process else '--processes']
            result, series = run_sampled(command)
        finally:
            if second is not None:
                second.stop()
        if not (folder / 'bag' / 'metadata.yaml').is_file():
            raise RuntimeError(f'no bag: {result.stdout}')
        topics = bag.read_bag(folder / 'bag')
        clock = sorted(t for t, _ in topics.get(contract.CLOCK.name, []))
        others = series.others_cores(clock[0] * 1e-9, clock[-1] * 1e-9) if len(clock) > 1 \
            else float('nan')
        logs = result.stdout + ''.join(
            path.read_text(errors='replace') for path in folder.glob('*.log'))
    stats = None
    for _, msg in topics.get(contract.PLANT_FAULTS.name, []):
        for event in contract.read_events(msg)[1]:
            if event['name'] == contract.PlantEvent.REALTIME_STATS:
                stats = event
    if stats is None:
        stats = _report_from_log(logs)
    if stats is None:
        raise RuntimeError(f'the plant reported no realtime statistics: {result.stdout}')
    failed = None
    if result.returncode != 0:
        lines = [line for line in result.stdout.splitlines() if line.startswith('case_a: ')]
        failed = lines[-1] if lines else f'exit {result.returncode}'
    verdict = _VERDICT.search(logs)
    steps = int(stats['steps'])
    return {'steps': steps, 'late': int(stats['late_steps']),
            'late_percent': 100.0 * int(stats['late_steps']) / max(steps, 1),
            'p50_s': float(stats['period_p50_s']), 'p99_s': float(stats['period_p99_s']),
            'max_s': float(stats['period_max_s']),
            'factor': float(stats.get('realtime_factor', 'nan')),
            'failed': failed, 'verdict': verdict.group(0) if verdict else '',
            'said_so': bool(verdict) and 'holds plant.step:' not in verdict.group(0),
            'load_average': load, 'others_cores': others, 'beside': beside}


#: (mode, delay, with a second graph, the late-command target judged)
CASES = (('four processes', 1, False, True), ('four processes', 0, False, False),
         ('one process', 1, True, True), ('one process', 0, True, False))


def judge(case, figures):
    """The targets of one case that were missed (empty: met)."""
    mode, delay, _, late_judged = case
    if mode == 'four processes' and delay == 0:
        return []  # reported
    missed = []
    if figures['failed']:
        missed.append('stable run')
    if late_judged and figures['late_percent'] >= LATE_LIMIT:
        missed.append(f'late < {LATE_LIMIT:g} %')
    if abs(figures['p50_s'] - STEP_S) > MEDIAN_TOLERANCE * STEP_S:
        missed.append('timer median within 2 %')
    if figures['p99_s'] >= TAIL_PERIODS * STEP_S:
        missed.append('timer p99 under 2 periods')
    return missed


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=10.0, help='simulated seconds')
    parser.add_argument('--json', type=Path, default=None, help='write the figures here')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + (os.getpid() + 37) % 100))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    print(f'realtime clock, {args.duration:g} s at 1 kHz, case (a)', flush=True)
    results, missed = [], []
    for case in CASES:
        mode, delay, beside, _ = case
        figures = measure(args.duration, mode == 'one process', delay, beside)
        misses = judge(case, figures)
        figures.update(mode=mode, delay=delay, missed=misses)
        results.append(figures)
        print(f'{mode}, control.delay_steps = {delay}'
              f'{", a second graph beside it" if beside else ""} '
              f'(load {figures["load_average"]}; other processes {figures["others_cores"]:.2f} '
              'cores):')
        print(f'  timer period: p50 {figures["p50_s"] * 1e3:.3f} ms, p99 '
              f'{figures["p99_s"] * 1e3:.3f} ms, max {figures["max_s"] * 1e3:.3f} ms over '
              f'{figures["steps"]} steps; real-time factor {figures["factor"]:.3f}')
        print(f'  late commands: {figures["late"]} of {figures["steps"]} steps '
              f'({figures["late_percent"]:.2f} %)')
        print(f'  at start: {figures["verdict"] or "(no verdict in the log)"}'[:400])
        if figures['failed']:
            print(f'  run ended early (not stable over {args.duration:g} s): '
                  f'{figures["failed"]}'[:400])
        if mode == 'four processes' and delay == 0:
            print('  reported')
        elif misses:
            said = ' (the plant said so at start)' if figures['said_so'] else ''
            print(f'  MISSED: {", ".join(misses)}{said}')
            missed.append(f'{mode} delay {delay}: {", ".join(misses)}')
        else:
            print('  targets met')
        sys.stdout.flush()
    if args.json is not None:
        args.json.write_text(json.dumps({'cases': results, 'duration_s': args.duration},
                                        indent=1,
                                        default=lambda v: None if v != v else v))
    if missed:
        print('TARGET MISSED: ' + '; '.join(missed))
        return 1
    print('targets met')
    return 0


if __name__ == '__main__':
    sys.exit(main())

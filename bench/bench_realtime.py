"""The ``realtime`` clock at 1 kHz over a 10 s run (issues 5 and 11).

Runs case (a) through ``flexlink run`` (one process, then four) with
``plant.clock = realtime`` (the plant steps on a 1 ms wall-clock timer with the latest command
held), and reads from the bag the plant's own report (``plant_faults``, status
``realtime_stats``): the wall-clock period between timer callbacks (p50, p99, max) and the
number of steps whose command came late (the ``realtime.fallback`` was applied). Also reports
the jitter of ``/clock`` as received by the recorder. Targets (issue 11): four processes
stable over the 10 s of case (a) (the run completes) with late commands < 5 % of the steps,
one process < 1 %; the timer period p99 is reported. A command computed from the state of
tick k that arrives before tick k + 1 is applied at k + 1; a later one counts as late. Each
mode runs with ``control.delay_steps`` 0 (the command of tick k must be back before tick
k + 1) and 1 (the command computed from tick k is applied at tick k + 1 with the law's one-step
prediction, so it has until tick k + 2: the configuration docs/controller.md recommends for
realtime runs); the targets are judged on delay 1. Figures are printed last; exits 1 when a
target is missed.
"""

import argparse
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile

import numpy as np

REPO = Path(__file__).resolve().parents[1]


#: The plant's closing report in its log (the same figures as its ``realtime_stats`` event).
_REPORT = re.compile(r'(\d+) realtime steps, (\d+) with a late command; step period p50 '
                     r'([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms')


def _report_from_log(text):
    found = _REPORT.findall(text)
    if not found:
        return None
    steps, late, p50, p99, top = found[-1]
    return {'steps': int(steps), 'late_steps': int(late), 'period_p50_s': float(p50) * 1e-3,
            'period_p99_s': float(p99) * 1e-3, 'period_max_s': float(top) * 1e-3}


def measure(duration, single_process, delay_steps=0):
    """One realtime run; return a dict of figures (``failed`` says why the run ended early).

    The plant's ``realtime_stats`` event is read from the bag; when the run ended before the
    recorder had it (a loop that diverges at once), from the plant's log line.
    """
    from flexlink_msgs_py import bag, contract
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / 'realtime'
        command = [str(Path(sys.executable).parent / 'flexlink'), 'run',
                   str(REPO / 'scenarios' / 'case_a.yaml'), '--duration', str(duration),
                   '--set', 'plant.clock=realtime', '--set', f'control.delay_steps={delay_steps}',
                   '--output', str(folder), '--no-analyze',
                   '--single-process' if single_process else '--processes']
        result = subprocess.run(command, capture_output=True, text=True)
        if not (folder / 'bag' / 'metadata.yaml').is_file():
            raise RuntimeError(f'no bag: {result.stdout}{result.stderr}')
        topics = bag.read_bag(folder / 'bag')
        logs = result.stdout + result.stderr + ''.join(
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
    clock_log = np.array(sorted(t for t, _ in topics.get(contract.CLOCK.name, [])), dtype=float)
    received = np.diff(clock_log) * 1e-9 if clock_log.size > 1 else np.zeros(1)
    return {'steps': int(stats['steps']), 'late': int(stats['late_steps']),
            'p50': float(stats['period_p50_s']), 'p99': float(stats['period_p99_s']),
            'max': float(stats['period_max_s']), 'clock_p50': np.percentile(received, 50),
            'clock_p99': np.percentile(received, 99), 'clock_max': received.max(),
            'failed': failed}


#: Largest share of late commands [%] per mode (issue 11).
LATE_LIMITS = {'one process': 1.0, 'four processes': 5.0}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--duration', type=float, default=10.0, help='simulated seconds')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + (os.getpid() + 37) % 100))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    results = {(mode, delay): measure(args.duration, mode == 'one process', delay)
               for mode in LATE_LIMITS for delay in (0, 1)}
    print(f'realtime clock, {args.duration:g} s at 1 kHz, case (a)')
    missed = []
    for (mode, delay), r in results.items():
        late = 100.0 * r['late'] / max(r['steps'], 1)
        judged = delay == 1
        print(f'{mode}, control.delay_steps = {delay}:')
        print(f'  timer period: p50 {r["p50"] * 1e3:.3f} ms, p99 {r["p99"] * 1e3:.3f} ms, '
              f'max {r["max"] * 1e3:.3f} ms over {r["steps"]} steps')
        print(f'  /clock at the recorder: p50 {r["clock_p50"] * 1e3:.3f} ms, p99 '
              f'{r["clock_p99"] * 1e3:.3f} ms, max {r["clock_max"] * 1e3:.3f} ms')
        limit = LATE_LIMITS[mode]
        verdict = ('met' if late < limit else 'MISSED') if judged else 'reported'
        print(f'  late commands: {r["late"]} of {r["steps"]} steps ({late:.1f} %, target '
              f'< {limit:g} % with the delay): {verdict}')
        if r['failed']:
            print(f'  run ended early (not stable over {args.duration:g} s): {r["failed"]}')
        if judged and late >= limit:
            missed.append(f'{mode} late commands')
        if judged and r['failed']:
            missed.append(f'{mode} stable run')
    if missed:
        print('TARGET MISSED: ' + ', '.join(missed))
        return 1
    print('targets met')
    return 0


if __name__ == '__main__':
    sys.exit(main())
